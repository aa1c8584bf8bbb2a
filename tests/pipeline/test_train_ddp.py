"""``python train.py trainer=ddp`` with the ALS solver: two CPU processes, each holding half of
the neighbour pairs, fit the model that one process fits."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import torchmanifold as tm

from .conftest import SMALL_TRAIN

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.xdist_group("ddp")   # one DDP run at a time: each starts 2 processes
@pytest.mark.integration
def test_train_py_ddp_als_equals_one_process(arm3_checkpoint, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, str(REPO / "train.py"), "trainer=ddp", "logger=none", "eval.figure=false",
           *SMALL_TRAIN, f"hydra.run.dir={tmp_path}"]
    proc = subprocess.run(cmd, timeout=300, env=env, cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "train_ddp_process_1.log").is_file()         # the second process ran
    one = tm.TangentSpaceModel.load(arm3_checkpoint)
    two = tm.TangentSpaceModel.load(tmp_path / "checkpoints" / "model.pt")
    fit_one, fit_two = one.meta["fit"], two.meta["fit"]
    assert fit_two["iterations"] == fit_one["iterations"] and fit_two["best"] == fit_one["best"]
    # Θ to 1e-8 of its size (its units are the normalised pair lengths'; the sums' order differs)
    size = one.theta.abs().max()
    assert (two.theta - one.theta).abs().max() <= 1e-8 * size
    torch.testing.assert_close(two.projector(one.anchors), one.projector(one.anchors),
                               rtol=0, atol=1e-8)
