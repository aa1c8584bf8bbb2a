import json
import math

import numpy as np
import pytest
import torch

from torchmanifold.experiments import nao_walk

from .conftest import points
from torchmanifold.skills.nao import NaoWalk, step_plans

KEYS = ("leg", "rmse", "time_s", "oracle_time_s", "stable_fraction", "obstacle_cleared_fraction")


def test_ball_sits_under_the_middle_of_the_step():
    plan = step_plans(3, "l_sole", torch.Generator().manual_seed(0))
    c = nao_walk.ball_centres(plan, radius=0.02)
    assert torch.allclose(c[:, :2], 0.5 * (plan.start + plan.goal)[:, :2])
    assert torch.allclose(c[:, 2], torch.full((3,), 0.02, dtype=torch.float64))
    apex = nao_walk.apex_targets(plan)
    assert torch.allclose(apex[:, 2], plan.apex)


def test_quick_run_of_one_leg(tmp_path, drawn):
    # trains on the 25 cached oracle steps (data/; the oracle makes them when missing)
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
        assert (tmp_path / name).is_file()
    check_swing_figure(drawn["nao_walk_left.png"], row)
    (panel,) = drawn["nao_walk_left_step.png"].axes                   # one step, one 3-D panel
    assert panel.get_title() == "generated left step (every third pose)"
    assert len(panel.get_lines()) > 10                                # the skeleton's links


def check_swing_figure(fig, row):
    """Figs. 19/22: top and side views of the swing foot paths; blocked steps: the generated
    path (red dashed), the one bent around the ball (blue) between the same end points, outside
    the ball."""
    top, side = fig.axes
    style = lambda ax, colour: [points(ln) for ln in ax.get_lines()  # noqa: E731
                                if ln.get_color() == colour and ln.get_marker() in ("None", "")]
    if not row["blocked"]:
        assert len(top.get_lines()) == row["solved_steps"] + 1        # + the stance foot marker
        return
    n = min(row["blocked"], 6)
    gen_top, gen_side = style(top, "tab:red"), style(side, "tab:red")
    bent_top, bent_side = style(top, "tab:blue"), style(side, "tab:blue")
    assert len(gen_top) == len(bent_top) == len(gen_side) == len(bent_side) == n
    assert len(top.patches) == len(side.patches) == n
    for i in range(n):
        gen = np.column_stack([gen_top[i], gen_side[i][:, 1]])       # (T, 3) in cm
        bent = np.column_stack([bent_top[i], bent_side[i][:, 1]])
        np.testing.assert_allclose(gen_top[i][:, 0], gen_side[i][:, 0])   # the same path
        np.testing.assert_allclose(bent[[0, -1]], gen[[0, -1]], atol=1e-6)
        ball = top.patches[i]
        centre = np.array([*ball.center, side.patches[i].center[1]])
        assert np.linalg.norm(bent - centre, axis=1).min() > ball.radius


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="legs"):
        nao_walk.main(legs=["middle"], out=tmp_path)
    with pytest.raises(ValueError, match="steps"):
        nao_walk.main(steps=1, out=tmp_path)
    assert NaoWalk("r_sole").stance == "l_sole"
