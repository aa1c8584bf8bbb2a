import json
import math

import pytest
import torch

from torchmanifold.experiments import nao_walk
from torchmanifold.skills.nao import NaoWalk, step_plans

KEYS = ("leg", "rmse", "time_s", "oracle_time_s", "stable_fraction", "obstacle_cleared_fraction")


def test_ball_sits_under_the_middle_of_the_step():
    plan = step_plans(3, "l_sole", torch.Generator().manual_seed(0))
    c = nao_walk.ball_centres(plan, radius=0.02)
    assert torch.allclose(c[:, :2], 0.5 * (plan.start + plan.goal)[:, :2])
    assert torch.allclose(c[:, 2], torch.full((3,), 0.02, dtype=torch.float64))
    apex = nao_walk.apex_targets(plan)
    assert torch.allclose(apex[:, 2], plan.apex)


def test_quick_run_of_one_leg(tmp_path):
    # trains on the 25 cached oracle steps (data/; about 35 s to make when missing)
    rows = nao_walk.main(quick=True, legs=["left"], steps=4, out=tmp_path, log=lambda *a: None)
    saved = json.loads((tmp_path / "nao_walk.json").read_text())
    assert len(saved) == len(rows) == 1
    row = saved[0]
    for key in KEYS:
        assert key in row, key
    assert row["leg"] == "left" and row["solved_steps"] == 4
    assert 0 < row["rmse"] < 0.1                       # the generated steps follow the oracle's
    assert row["stable_fraction"] >= 0.9
    assert row["ik_residual_max"] < 1e-3
    assert 0 < row["time_s"] and 0 < row["oracle_time_s"]
    if row["blocked"]:
        assert row["obstacle_cleared_fraction"] >= 0.5
        assert row["obstacle_min_clearance"] > 0
    else:
        assert row["obstacle_cleared_fraction"] is None or math.isnan(row["obstacle_cleared_fraction"])
    for name in ("nao_walk_left.png", "nao_walk_left_step.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="legs"):
        nao_walk.main(legs=["middle"], out=tmp_path)
    with pytest.raises(ValueError, match="steps"):
        nao_walk.main(steps=1, out=tmp_path)
    assert NaoWalk("r_sole").stance == "l_sole"
