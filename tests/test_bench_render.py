"""bench/render.py: the Benchmarks page rendered from bench/results/*.json, and the committed
results it renders (one per benchmark script, each naming its machine)."""
from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench"


def _render_module():
    spec = importlib.util.spec_from_file_location("bench_render", BENCH / "render.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


render = _render_module()

META = {"cpu_model": "Planted CPU 9000", "cores": 16, "cores_available": 4, "torch_threads": 1,
        "load_average_start": [0.25, 0.5, 1.0], "load_average_end": [0.3, 0.5, 1.0],
        "torch": "9.9.9", "python": "3.99.1", "device": "cpu, cuda",
        "cuda_device": "Planted GPU", "date": "2031-02-03T04:05:06+00:00", "duration_s": 42.0,
        "commit": "0123456789abcdef0123456789abcdef01234567", "dirty": True,
        "command": "python bench/bench_planted.py --quick", "settings": {"quick": True}}


def planted(folder: Path) -> Path:
    """A results folder holding one result of two sections."""
    folder.mkdir(parents=True, exist_ok=True)
    result = {
        "benchmark": "planted", "script": "bench/bench_planted.py", "title": "Planted timings",
        "meta": META, "extra": {"raw": [1, 2, 3]},
        "sections": [
            {"name": "batching", "columns": None, "ratio_columns": None,
             "note": "speedup = loop / batched",
             "rows": [{"B": 1, "batched_s": 0.5, "speedup": 12.345, "ok": True,
                       "missing": None, "per_round": [1.0, 2.0]},
                      {"B": 1024, "batched_s": 1.23456789e-05, "speedup": 0.5, "ok": False,
                       "missing": None, "per_round": [3.0]}]},
            {"name": "ratios", "columns": ["code", "step_us"], "ratio_columns": ["step_us"],
             "note": None, "rows": [{"code": "baseline / this", "step_us": 3.14159,
                                     "hidden": 7}]}]}
    (folder / "planted.json").write_text(json.dumps(result))
    return folder


def test_render_tables_values_and_machine(tmp_path):
    md = render.render(planted(tmp_path / "results"))
    # the first section: every scalar column (the list column left out), ratios with a ×
    assert "| B | batched_s | speedup | ok | missing |" in md
    assert "| 1 | 0.5 | 12.3× | yes | — |" in md
    assert "| 1024 | 1.235e-05 | 0.5× | no | — |" in md
    assert "per_round" not in md
    # the second: only its named columns, the named ratio column as a ratio
    assert "| code | step_us |" in md
    assert "| baseline / this | 3.14× |" in md
    assert "hidden" not in md
    assert "speedup = loop / batched." in md
    # the machine line and the index name machine, cores, threads, torch, device, commit, date
    for text in ("machine: Planted CPU 9000", "16 cores (4 available)", "torch threads: 1",
                 "0.25 / 0.50 / 1.00", "torch 9.9.9", "Python 3.99.1",
                 "device: cpu, cuda (Planted GPU)", "commit `0123456789 (dirty)`",
                 "date: 2031-02-03T04:05:06+00:00", "`python bench/bench_planted.py --quick`"):
        assert text in md, text
    assert ("| planted | bench/bench_planted.py | Planted CPU 9000 | 16 | 9.9.9 | "
            "cpu, cuda (Planted GPU) | 0123456789 (dirty) | 2031-02-03T04:05:06+00:00 |") in md
    assert "## planted: Planted timings" in md and "### planted: ratios" in md


def test_render_rejects_a_file_that_is_no_result(tmp_path):
    (tmp_path / "bad.json").write_text(json.dumps({"rows": []}))
    with pytest.raises(ValueError, match="bad.json"):
        render.render(tmp_path)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        render.render(tmp_path)


def test_cli_writes_the_markdown(tmp_path):
    folder = planted(tmp_path / "results")
    out = tmp_path / "docs" / "benchmarks_generated.md"
    render.main(["--results", str(folder), "--out", str(out)])
    assert out.read_text() == render.render(folder)


def test_hook_replaces_the_marker_on_the_benchmarks_page_only(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "RESULTS", planted(tmp_path / "results"))
    page_md = "# Benchmarks\n\nIntro.\n\n<!-- bench-results -->\n\nOutro.\n"
    page = SimpleNamespace(file=SimpleNamespace(src_uri="benchmarks.md"))
    out = render.on_page_markdown(page_md, page, config={}, files=None)
    assert render.MARKER not in out
    assert out.startswith("# Benchmarks\n\nIntro.\n\n| result |")
    assert "| 1 | 0.5 | 12.3× | yes | — |" in out and out.endswith("\n\nOutro.\n")
    other = SimpleNamespace(file=SimpleNamespace(src_uri="concepts.md"))
    assert render.on_page_markdown(page_md, other, config={}, files=None) == page_md


def test_render_imports_neither_torch_nor_the_library():
    code = ("import importlib.util, sys\n"
            f"spec = importlib.util.spec_from_file_location('r', {str(BENCH / 'render.py')!r})\n"
            "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
            "m.render()\n"
            "assert 'torch' not in sys.modules and 'torchmanifold' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_every_bench_script_has_a_committed_result_with_its_machine():
    results = render.load(render.RESULTS)
    scripts = {r["script"] for r in results}
    for path in sorted(BENCH.glob("bench_*.py")):
        assert f"bench/{path.name}" in scripts, f"no bench/results JSON from bench/{path.name}"
    for r in results:
        missing = [k for k in render.META_KEYS if k not in r["meta"]]
        assert not missing, f"{r['file']} lacks {missing}"
        assert r["meta"]["cpu_model"] and r["meta"]["commit"] and r["meta"]["date"]
        assert r["sections"] and all(s["rows"] for s in r["sections"]), r["file"]
    render.render(render.RESULTS)                       # every result renders
    if shutil.which("git") and (REPO / ".git").exists():
        tracked = subprocess.run(["git", "-C", str(REPO), "ls-files", "bench/results"],
                                 capture_output=True, text=True, check=True).stdout.split()
        for r in results:
            assert f"bench/results/{r['file']}" in tracked, f"{r['file']} is not committed"


def test_inline_figures_are_read_from_the_results(tmp_path):
    results = planted(tmp_path / "results")
    text = ("batched <!--bench:planted:batching:B=1024:speedup--> faster; step "
            "<!--bench:planted:ratios:*=*:step_us--> and <!--bench:planted:batching:B=1&ok=True:batched_s-->")
    assert render.figures(text, results) == "batched 0.5× faster; step 3.14× and 0.5"
    for bad in ("<!--bench:nothing:batching:B=1:speedup-->",
                "<!--bench:planted:nosection:B=1:speedup-->",
                "<!--bench:planted:batching:B=7:speedup-->",
                "<!--bench:planted:batching:B=1:nocolumn-->",
                "<!--bench:planted:batching:B:speedup-->"):
        with pytest.raises(ValueError, match="bench:"):
            render.figures(bad, results)
