"""Processes as the fault tests see them (Linux's /proc): whether one is alive (a zombie is
not), its children and all its descendants."""
from __future__ import annotations

from pathlib import Path


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def _parents() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        kids.setdefault(ppid, []).append(int(stat.parent.name))
    return kids


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    return _parents().get(pid, [])


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, their children, ...)."""
    kids, out, todo = _parents(), set(), [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.add(k)
            todo.append(k)
    return out
