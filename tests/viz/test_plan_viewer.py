"""plan.py's viewer switches: viewer.record writes a recording without blocking (fast tier);
viewer.serve serves the plan at a printed URL until Ctrl-C (integration tier, a real process)."""
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.pipeline.conftest import SMALL_TRAIN, compose_config

pytest.importorskip("viser", reason="the viz extra is not installed (pip install -e \".[viz]\")")

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from torchmanifold.pipeline.train import run

    out = tmp_path_factory.mktemp("viewer_model")
    return Path(run(compose_config("train", SMALL_TRAIN + ["logger=none"], output_dir=out))
                ["checkpoint"])


def test_record_switch(checkpoint, tmp_path):
    from torchmanifold.pipeline.plan import run

    rec = tmp_path / "rec" / "plan.html"
    cfg = compose_config("plan", [f"checkpoint={checkpoint}", "queries.n=2", "num_points=6",
                                  "logger=none", "figure=false", f"viewer.record={rec}",
                                  "obstacles=[{type: sphere, center: [0.3, 0.45], radius: 0.05}]"],
                         output_dir=tmp_path / "out")
    summary = run(cfg)
    assert summary["files"]["recording"] == str(rec)
    data = rec.read_bytes()
    assert b"__VISER_EMBED_DATA__" in data and len(data) > 100_000


def test_record_switch_with_the_oracle_baseline(checkpoint, tmp_path, monkeypatch):
    from torchmanifold.pipeline import plan as plan_module
    from torchmanifold.viz import Viewer

    shown = {}
    original = Viewer.show_path

    def spy(self, result, **kw):
        shown.update(kw)
        return original(self, result, **kw)
    monkeypatch.setattr(Viewer, "show_path", spy)
    rec = tmp_path / "plan.viser"
    cfg = compose_config("plan", [f"checkpoint={checkpoint}", "queries.n=2", "num_points=6",
                                  "logger=none", "figure=false", f"viewer.record={rec}",
                                  "viewer.baseline=oracle"], output_dir=tmp_path / "out")
    assert plan_module.run(cfg)["files"]["recording"] == str(rec) and rec.stat().st_size > 0
    assert shown["baseline"] == "oracle" and shown["skill"] is not None


def test_viewer_is_off_by_default(checkpoint, tmp_path):
    from torchmanifold.pipeline.plan import run

    cfg = compose_config("plan", [f"checkpoint={checkpoint}", "queries.n=1", "num_points=5",
                                  "logger=none", "figure=false"], output_dir=tmp_path)
    assert cfg.viewer.serve is False and cfg.viewer.record is None
    assert "recording" not in run(cfg)["files"]


@pytest.mark.parametrize("override, pattern", [("viewer.port=0", "viewer.port"),
                                               ("viewer.record=plan.png", "viewer.record"),
                                               ("viewer.baseline=ghost", "viewer.baseline")])
def test_bad_viewer_settings(tmp_path, override, pattern):
    from torchmanifold.pipeline.plan import run
    from torchmanifold.pipeline.schema import PipelineConfigError

    cfg = compose_config("plan", [override], output_dir=tmp_path)
    with pytest.raises(PipelineConfigError, match=pattern):
        run(cfg)


@pytest.mark.integration
def test_serve_switch_until_ctrl_c(checkpoint, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1",
           "PYTHONPATH": str(REPO)}
    from torchmanifold.viz import free_port

    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, str(REPO / "plan.py"), f"checkpoint={checkpoint}", "queries.n=2",
         "num_points=6", "logger=none", "figure=false", "viewer.serve=true",
         f"viewer.port={port}", f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url, lines, end = None, [], time.monotonic() + 240
        while url is None and time.monotonic() < end:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line)
            m = re.search(r"serving the plan at (http://\S+)", line)
            url = m.group(1) if m else None
        assert url == f"http://127.0.0.1:{port}", "".join(lines)[-3000:]
        assert (tmp_path / "run" / "summary.json").is_file()    # outputs written before serving
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read(2000).lower()
        time.sleep(1.0)
        assert proc.poll() is None                                # still serving
        proc.send_signal(signal.SIGINT)                           # Ctrl-C
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_train_records_the_fitted_skills_data(tmp_path):
    """train.py's viewer switch: the training states as a tip cloud, recorded after the
    checkpoint is saved; a demonstration skill (no robot) is refused before any work."""
    from torchmanifold.pipeline.schema import PipelineConfigError
    from torchmanifold.pipeline.train import run

    rec = tmp_path / "data.html"
    summary = run(compose_config("train", SMALL_TRAIN + ["logger=none", f"viewer.record={rec}"],
                                 output_dir=tmp_path / "out"))
    assert summary["files"]["recording"] == str(rec) and rec.stat().st_size > 100_000
    assert Path(summary["checkpoint"]).is_file()
    with pytest.raises(PipelineConfigError, match="viewer.record: skill lasa"):
        run(compose_config("train", ["skill=lasa", "skill.per_demo=20", "logger=none",
                                     "callbacks=none", f"viewer.record={rec}"],
                           output_dir=tmp_path / "lasa"))


def test_a_viewer_switch_without_the_extra_fails_before_any_work(tmp_path, monkeypatch):
    from torchmanifold._extras import MissingExtraError
    from torchmanifold.pipeline.train import run

    def missing(module, what="", hint=""):
        raise MissingExtraError("viser", what, hint)
    monkeypatch.setattr("torchmanifold.viz._deps.require", missing)
    cfg = compose_config("train", SMALL_TRAIN + ["logger=none", "viewer.serve=true"],
                         output_dir=tmp_path)
    with pytest.raises(MissingExtraError, match="viz"):
        run(cfg)
    assert not Path(cfg.paths.checkpoint).exists()             # no data made, nothing fitted
