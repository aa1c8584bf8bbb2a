"""The package's source keeps to the project's standards: docstrings and comments state contracts
(no measured times, speed ratios, machine states, work-item numbers or references to notes outside
the repository), modules of one job (at most 450 lines, functions at most 80)."""
from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "torchmanifold"
SOURCES = sorted(PACKAGE.rglob("*.py"))

NUMBER = r"\d+(?:[.,]\d+)?(?:\s*[–-]\s*\d+(?:[.,]\d+)?)?"
TIME_UNIT = r"(?:ns|µs|us|ms|s|sec|secs|seconds?|min|minutes?|h|hours?)\b"
#: phrases that report a measurement, a machine state or history rather than a contract
FORBIDDEN = {
    "measured duration": re.compile(
        rf"(?:~|≈|\babout|\baround|\broughly|\btakes?|\btook|\bspends?|\bneeds?)\s*{NUMBER}\s*{TIME_UNIT}"
        rf"|{NUMBER}\s*(?:ns|µs|us|ms)\s+(?:per|each|a|an|on|against)\b", re.IGNORECASE),
    "speed ratio": re.compile(
        rf"{NUMBER}\s*[×x]\s*(?:faster|slower|quicker|speed-?up|the evaluations|the best)"
        rf"|~\s*{NUMBER}\s*[×x]|\bspeed-?ups? of\s*{NUMBER}"
        r"|\bmeasured(?::\s*$|\s*\(|\s+\d|\s+(?:at|for)\s+[^.;,)]*\d|\s+with\b)", re.IGNORECASE),
    "machine state": re.compile(
        r"\bquiet machine|\bloaded machine|\bmachine (?:is|was) (?:loaded|quiet|shared)"
        r"|\bcores? shared|\bshared cores|\bload(?: average)? (?:of )?\d|\bagents\b", re.IGNORECASE),
    "work item": re.compile(r"\bissues?\s*#?\d+|\bPR\s*#?\d+|\bwork items?\b", re.IGNORECASE),
    "outside note": re.compile(r"\bDESIGN(?:\.md)?\b|\bdesign notes?\b"),
}


def prose(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every comment and docstring of a source file."""
    src = path.read_text()
    out = [(tok.start[0], tok.string) for tok in tokenize.generate_tokens(io.StringIO(src).readline)
           if tok.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                first = body[0].lineno
                out += [(first + i, line) for i, line in enumerate(body[0].value.value.splitlines())]
        # attribute docstrings (a string right after an assignment)
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            continue
        for i, stmt in enumerate(body[1:], start=1):
            prev = body[i - 1]
            if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) \
                    and isinstance(stmt.value.value, str) and isinstance(prev, (ast.Assign, ast.AnnAssign)):
                out += [(stmt.lineno + j, line) for j, line in enumerate(stmt.value.value.splitlines())]
    return out


def violations(path: Path) -> list[str]:
    found = []
    for line, text in prose(path):
        for kind, pattern in FORBIDDEN.items():
            m = pattern.search(text)
            if m:
                found.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {kind}: {m.group(0)!r} in {text.strip()!r}")
    return found


@pytest.mark.parametrize("text", [
    "# sklearn takes ~1 s to import", "it runs in about 0.4 s", "a worker starts in ~0.05 s",
    "3× faster per operation", "measured 2× faster at B = 1024", "on the quiet machine",
    "2 cores shared by four agents", "Executable paths (issue 17)", "Public API (DESIGN §3)",
    "0.1–0.2 µs per matrix on dispatch", "(objective ~10× the best)", "takes 3 ms",
    "Measured (300 training states, 100 projections)", "(measured for E = 400…20 000)",
])
def test_the_check_catches_lab_notebook_phrases(text):
    assert any(p.search(text) for p in FORBIDDEN.values()), text


@pytest.mark.parametrize("text", [
    "§IV-C: the projection (Algorithm 2, Eq. 7)", "dt = 2 ms, the control period",
    "σ = 2 × the mean distance from each centre to its nearest other centre",
    "tolerance 1e-8 of the path length", "radius 0.4 × the smaller task distance",
    "Time limit of both rollouts: 2 × the demonstrations' duration.",
    "Clearance of a path of waypoints, measured on the continuous path.",
])
def test_the_check_lets_contracts_through(text):
    assert not any(p.search(text) for p in FORBIDDEN.values()), text


def test_docstrings_and_comments_are_contracts_not_a_lab_notebook():
    found = [v for path in SOURCES for v in violations(path)]
    assert not found, "\n".join(found)


MAX_MODULE_LINES, MAX_FUNCTION_LINES = 450, 80


def test_modules_and_functions_are_small():
    too_long = []
    for path in SOURCES:
        src = path.read_text()
        if src.count("\n") > MAX_MODULE_LINES:
            too_long.append(f"{path.relative_to(PACKAGE.parent)}: {src.count(chr(10))} lines")
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    too_long.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {node.name} {n} lines")
    assert not too_long, "\n".join(too_long)
