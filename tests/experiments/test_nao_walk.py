import json
import math
import types

import numpy as np
import pytest
import torch

from torchmanifold.experiments import nao_walk

from .conftest import points
from torchmanifold.planning.obstacles import ObstacleSettings
from torchmanifold.skills.nao import NaoWalk
from torchmanifold.skills.nao_steps import step_plans

KEYS = ("leg", "rmse", "time_s", "oracle_time_s", "stable_fraction", "obstacle_cleared_fraction")


def test_ball_sits_under_the_middle_of_the_step():
    plan = step_plans(3, "l_sole", torch.Generator().manual_seed(0))
    c = nao_walk.ball_centres(plan, radius=0.02)
    assert torch.allclose(c[:, :2], 0.5 * (plan.start + plan.goal)[:, :2])
    assert torch.allclose(c[:, 2], torch.full((3,), 0.02, dtype=torch.float64))
    apex = nao_walk.apex_targets(plan)
    assert torch.allclose(apex[:, 2], plan.apex)


def test_every_ball_leaves_the_fixed_feet_the_margin():
    """ball_radii: the 1.5 cm ball where the step's feet keep (1 + η) × 5 mm from it, else the
    largest ball that does (then exactly that clearance), none where no ball does — so no
    blocked step asks the solver for a clearance its fixed ends break."""
    plan = step_plans(400, "l_sole", torch.Generator().manual_seed(3))
    big, need = nao_walk.BALL_RADIUS, (1 + ObstacleSettings().smooth_buffer) * nao_walk.CLEARANCE
    r = nao_walk.ball_radii(plan)
    c = nao_walk.ball_centres(plan, r)

    def gap(radius, centres):
        return torch.stack([(f - centres).norm(dim=-1) - radius
                            for f in (plan.start, plan.goal)]).amin(0)

    ball = r > 0
    assert bool(((r >= 0) & (r <= big)).all()) and bool((gap(r, c)[ball] >= need - 1e-12).all())
    small = r < big
    assert 0 < int(small.sum()) < len(r) and int((~ball).sum()) < int(small.sum())
    assert bool((gap(big, nao_walk.ball_centres(plan))[small] < need).all())   # needed there
    shrunk = small & ball
    torch.testing.assert_close(gap(r, c)[shrunk], torch.full_like(r[shrunk], need))
    length = (plan.goal - plan.start).norm(dim=-1)
    assert bool(((r == 0) == (length <= 2 * need)).all())
    # planted: a 2 cm step on the floor: r = (h² − m²) / (2m), h = 1 cm, m = 5.25 mm
    two = types.SimpleNamespace(start=torch.tensor([[0.0, 0.1, 0.0]], dtype=torch.float64),
                                goal=torch.tensor([[0.02, 0.1, 0.0]], dtype=torch.float64))
    assert float(nao_walk.ball_radii(two)) == pytest.approx((0.01 ** 2 - need ** 2) / (2 * need))


@pytest.mark.integration
def test_the_full_run_clears_every_blocked_step(recwarn):
    """The full experiment's 50 steps per leg (CV skipped): the solver reports every blocked
    step clear, and none starts or ends inside the margin."""
    for leg in nao_walk.LEGS:
        row, _ = nao_walk.run_leg(leg, nao_walk.STEPS, nao_walk.TRAIN_STEPS, nao_walk.D,
                                  nao_walk.KERNELS, log=lambda *a: None, cv=False)
        assert row["blocked"] >= 40 and row["obstacle_cleared_fraction"] == 1.0, leg
        assert row["obstacle_no_contact_fraction"] == 1.0
        assert row["obstacle_min_clearance"] >= nao_walk.CLEARANCE
    assert not [w for w in recwarn if "inside an obstacle" in str(w.message)]


@pytest.mark.integration
def test_quick_run_of_one_leg(tmp_path, drawn):
    # trains on the 25 cached oracle steps (data/; made by the oracle when missing)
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
        assert row["obstacle_cleared_fraction"] == 1.0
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
