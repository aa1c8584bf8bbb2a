"""Render the Benchmarks page from ``bench/results/*.json`` (what ``bench/common.write`` writes).

Each result becomes a section: its title, the line naming what it was measured on (cpu model,
cores, torch threads, load average at start, torch, Python, device, commit, date, command), and
one table per section of the result; columns that hold ratios are shown as ``12.3×``.

Two ways to use it, both reading JSON only (neither torch nor torchmanifold is imported, so
it runs in a docs-only environment):

- the command line: ``python bench/render.py`` prints the markdown,
  ``python bench/render.py --out docs/benchmarks_generated.md`` writes it
  (``--results DIR`` reads another folder);
- a MkDocs hook (``hooks: [bench/render.py]`` in mkdocs.yml): on the page whose file is
  ``benchmarks.md``, the line ``<!-- bench-results -->`` is replaced by the rendered results;
  on every page, an inline figure ``<!--bench:NAME:SECTION:KEY=VALUE:COLUMN-->`` (the column of
  the first row of section SECTION of ``bench/results/NAME.json`` whose KEY reads VALUE; several
  conditions joined by ``&``; ``*=*`` for the first row) is replaced by that value, formatted as
  in the tables, so that a figure quoted in prose is regenerated with its result.

Raises ValueError naming the file when a result is not valid JSON or lacks the result keys, and
naming the reference when an inline figure names no existing value.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
MARKER = "<!-- bench-results -->"
PAGE = "benchmarks.md"
FIGURE = re.compile(r"<!--bench:([\w.-]+):([^:>]+):([^:>]+):([^>]+?)-->")   # COLUMN may hold ':'

#: the keys every result's ``meta`` carries (written by bench/common.py's ``metadata``)
META_KEYS = ("cpu_model", "cores", "torch_threads", "load_average_start", "load_average_end",
             "torch", "python", "device", "cuda_device", "date", "duration_s", "commit", "dirty",
             "command", "settings")
RESULT_KEYS = ("benchmark", "script", "title", "meta", "sections")
SCALARS = (type(None), bool, int, float, str)


def load(results: Path = RESULTS) -> list[dict]:
    """Every ``*.json`` result in ``results``, sorted by script then name (a missing folder:
    none). Each gets ``"file"``, its file name."""
    out = []
    for path in sorted(Path(results).glob("*.json")):
        try:
            result = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON ({err})") from None
        missing = [k for k in RESULT_KEYS if not isinstance(result, dict) or k not in result]
        if missing:
            raise ValueError(f"{path}: not a benchmark result, it lacks {missing}")
        result["file"] = path.name
        out.append(result)
    return sorted(out, key=lambda r: (r["script"], r["benchmark"]))


def is_ratio(column: str, section: dict) -> bool:
    """Whether ``column`` holds ratios: named in the section's ``ratio_columns``, or (when the
    section names none) named like one: a ``_``-separated word of it is ``ratio``, ``speedup``
    or ``over`` (``fk_ratio``, ``speedup_cpu``, ``cuda_over_cpu``; not ``iterations``)."""
    named = section.get("ratio_columns")
    if named is not None:
        return column in named
    return bool({"ratio", "speedup", "over"} & set(column.lower().split("_")))


def cell(value, ratio: bool = False) -> str:
    """One table cell: floats with 4 significant digits (ratios with 3 and a ×), booleans as
    yes / no, None as —, short lists joined; ``|`` escaped."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)) and ratio:
        return f"{value:.3g}×"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return ", ".join(cell(v, ratio) for v in value)
    if isinstance(value, dict):
        return ", ".join(f"{k}: {cell(v, ratio)}" for k, v in value.items())
    return str(value).replace("|", "\\|").replace("\n", " ")


def columns(section: dict) -> list[str]:
    """The section's ``columns``, or every key that holds a scalar in some row, in order."""
    if section.get("columns"):
        return list(section["columns"])
    out = []
    for row in section["rows"]:
        for key, value in row.items():
            if key not in out and isinstance(value, SCALARS):
                out.append(key)
    return out


def table(section: dict) -> str:
    """The section's rows as a markdown table (an empty section: a line saying so)."""
    rows, cols = section["rows"], columns(section)
    if not rows or not cols:
        return "*(no rows)*"
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in rows:
        lines.append("| " + " | ".join(cell(row.get(c), is_ratio(c, section)) for c in cols)
                     + " |")
    return "\n".join(lines)


def short_commit(meta: dict) -> str:
    commit = meta.get("commit")
    if not commit:
        return "unknown"
    return commit[:10] + (" (dirty)" if meta.get("dirty") else "")


def load_average(meta: dict) -> str:
    load = meta.get("load_average_start")
    return " / ".join(f"{v:.2f}" for v in load) if load else "unknown"


def machine(meta: dict) -> str:
    """The line naming what a result was measured on."""
    device = meta.get("device") or "unknown"
    if meta.get("cuda_device"):
        device += f" ({meta['cuda_device']})"
    cores = f"{meta.get('cores', 'unknown')} cores"
    if meta.get("cores_available") not in (None, meta.get("cores")):
        cores += f" ({meta['cores_available']} available)"
    parts = [f"machine: {meta.get('cpu_model', 'unknown')}", cores,
             f"torch threads: {meta.get('torch_threads', 'unknown')}",
             f"load average at start (1 / 5 / 15 min): {load_average(meta)}",
             f"torch {meta.get('torch', 'unknown')}", f"Python {meta.get('python', 'unknown')}",
             f"device: {device}", f"commit `{short_commit(meta)}`",
             f"date: {meta.get('date', 'unknown')}"]
    return " · ".join(parts)


def note(text: str) -> str:
    return text.replace("*", "\\*")


def render_result(result: dict, level: int = 2) -> str:
    """One result: a heading, its machine line and command, and one table per section."""
    meta = result["meta"]
    out = [f"{'#' * level} {result['benchmark']}: {note(result['title'])}", "",
           machine(meta) + "  ", f"command: `{meta.get('command', 'unknown')}`"
           + (f" ({meta['duration_s']:.0f} s)" if meta.get("duration_s") is not None else "")
           + f" · file: `bench/results/{result.get('file', result['benchmark'] + '.json')}`",
           ""]
    sections = result["sections"]
    for sec in sections:
        if len(sections) > 1:
            out += [f"{'#' * (level + 1)} {result['benchmark']}: {sec['name']}", ""]
        if sec.get("note"):
            out += [note(sec["note"]) + ".", ""]
        out += [table(sec), ""]
    return "\n".join(out)


def index(results: list[dict]) -> str:
    """One row per result: where it is, what it ran on, when, from which commit."""
    lines = ["| result | script | machine | cores | torch | device | commit | date |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        m = r["meta"]
        device = m.get("device", "unknown") + (f" ({m['cuda_device']})"
                                              if m.get("cuda_device") else "")
        lines.append("| " + " | ".join(cell(v) for v in (
            r["benchmark"], r["script"], m.get("cpu_model"), m.get("cores"), m.get("torch"),
            device, short_commit(m), m.get("date"))) + " |")
    return "\n".join(lines)


def render(results: Path = RESULTS, level: int = 2) -> str:
    """The markdown of every result in ``results``: an index table, then each result."""
    loaded = load(results)
    if not loaded:
        return f"*(no benchmark results in `{Path(results).name}/`)*\n"
    return "\n".join([index(loaded), ""] + [render_result(r, level) for r in loaded])


def figure(results: Path, name: str, section: str, where: str, column: str) -> str:
    """One value of a result, formatted as in its table (see the module docstring)."""
    ref = f"<!--bench:{name}:{section}:{where}:{column}-->"
    conditions = [c.split("=", 1) for c in where.split("&")]
    if any(len(c) != 2 for c in conditions):
        raise ValueError(f"{ref}: expected KEY=VALUE conditions joined by '&'")
    path = Path(results) / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"{ref}: no result {path}")
    result = json.loads(path.read_text())
    for sec in result["sections"]:
        if sec["name"] != section:
            continue
        for row in sec["rows"]:
            if all(k == "*" or str(row.get(k)) == v for k, v in conditions):
                if column not in row:
                    raise ValueError(f"{ref}: the row has no column {column!r}")
                return cell(row[column], is_ratio(column, sec))
        raise ValueError(f"{ref}: no row of section {section!r} with {where}")
    raise ValueError(f"{ref}: {path.name} has no section {section!r}")


def figures(markdown: str, results: Path = RESULTS) -> str:
    """``markdown`` with every inline figure replaced by its value."""
    return FIGURE.sub(lambda m: figure(results, *m.groups()), markdown)


def on_page_markdown(markdown, page, config, files):
    """MkDocs hook: inline figures on every page; on ``benchmarks.md``, the marker line becomes
    the rendered results."""
    markdown = figures(markdown)
    src = getattr(page.file, "src_uri", None) or getattr(page.file, "src_path", "")
    if Path(src).as_posix() != PAGE or MARKER not in markdown:
        return markdown
    rendered = render(RESULTS).rstrip("\n")
    return "\n".join(rendered if line.strip() == MARKER else line
                     for line in markdown.split("\n"))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=RESULTS,
                        help="the folder of result JSON files (default: bench/results)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the markdown here instead of printing it")
    parser.add_argument("--level", type=int, default=2, help="heading level of each result")
    args = parser.parse_args(argv)
    text = render(args.results, args.level)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
