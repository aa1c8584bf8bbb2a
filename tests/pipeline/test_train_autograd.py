"""``train.py model.solver=autograd``: the pipeline's autograd fit ends converged by the
stationarity test, a short run says it did not (console, summary, TensorBoard, with the measure),
and a two-process DDP run trains the Θ of one process."""
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import torchmanifold as tm
from torchmanifold.pipeline.train import format_summary, run

from .conftest import REPO, compose_config

AUTOGRAD = ["model.solver=autograd", "data.progress=false", "callbacks=none"]


def _scalars(out: Path, tag: str) -> list[float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    return [e.value for e in acc.Scalars(tag)]


def test_autograd_run_ends_converged_by_stationarity(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="torchmanifold.pipeline.train")
    s = run(compose_config("train", AUTOGRAD, output_dir=tmp_path))
    assert s["converged"] and s["iterations"] < 300
    assert s["stationarity"] is not None and 0 <= s["stationarity"] <= s["tol"] == 1e-3
    assert "converged after" in s["convergence"] and "NOT" not in s["convergence"]
    assert any("fit: converged after" in r.getMessage() for r in caplog.records)
    assert f"{s['stationarity']:.3e}" in format_summary(s)
    assert _scalars(tmp_path, "fit/converged")[-1] == 1.0
    assert _scalars(tmp_path, "fit/stationarity")[-1] == pytest.approx(s["stationarity"], rel=1e-6)
    # the logged per-epoch measure of the kept restart ends at the same value
    assert _scalars(tmp_path, "train/stationarity")[-1] == pytest.approx(s["stationarity"],
                                                                          rel=1e-6)
    # as good a model as ALS's on the same data
    model = tm.TangentSpaceModel.load(s["checkpoint"])
    assert model.meta["settings"]["solver"] == "autograd"
    assert s["heldout_error"] < 1e-3


def test_short_autograd_run_reports_not_converged(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="torchmanifold.pipeline.train")
    s = run(compose_config("train", AUTOGRAD + ["model.max_iter=3"], output_dir=tmp_path))
    assert not s["converged"] and s["iterations"] == 3
    assert s["stationarity"] > s["tol"]
    line = s["convergence"]
    assert line.startswith("NOT converged: stopped at max_iter = 3") and \
        f"stationarity {s['stationarity']:.3e} > tol" in line
    warned = [r for r in caplog.records if r.levelno == logging.WARNING and "NOT converged" in
              r.getMessage()]
    assert warned and f"{s['stationarity']:.3e}" in warned[0].getMessage()
    assert line in format_summary(s)
    assert _scalars(tmp_path, "fit/converged")[-1] == 0.0
    assert _scalars(tmp_path, "fit/stationarity")[-1] == pytest.approx(s["stationarity"], rel=1e-6)


@pytest.mark.xdist_group("ddp")   # one DDP run at a time: each starts 2 processes
@pytest.mark.integration
def test_ddp_train_py_equals_one_process(tmp_path):
    """``python train.py model.solver=autograd trainer=ddp`` on 2 CPU processes fits what one
    process fits (full batches: L-BFGS): the same epochs, restart and convergence, the objective
    to 1e-8 and Θ to 1e-6 of its size (measured 1.9e-10 and 1.7e-8: the processes sum the pairs
    in another order)."""
    from torchmanifold.manifold.evaluation import subspace_sine

    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MPLBACKEND="Agg")
    common = AUTOGRAD + ["logger=none", "eval.figure=false"]
    models = {}
    for name, extra in (("ddp", ["trainer=ddp"]), ("one", [])):
        out = tmp_path / name
        proc = subprocess.run([sys.executable, str(REPO / "train.py"), *common, *extra,
                               f"hydra.run.dir={out}"], cwd=REPO, env=env, timeout=600,
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        models[name] = tm.TangentSpaceModel.load(out / "checkpoints" / "model.pt")
    a, b = models["ddp"], models["one"]
    fa, fb = a.meta["fit"], b.meta["fit"]
    assert fa["converged"] and fb["converged"]
    assert (fa["iterations"], fa["best"]) == (fb["iterations"], fb["best"])
    assert fa["objective"][fa["best"]][-1] == pytest.approx(fb["objective"][fb["best"]][-1],
                                                            rel=1e-8)
    with torch.no_grad():
        sines = subspace_sine(a.orthonormal_basis(a.anchors), b(a.anchors))
        rel = float((a.theta - b.theta).abs().max() / b.theta.abs().max())
    assert float(sines.max()) < 1e-6
    assert rel < 1e-6
