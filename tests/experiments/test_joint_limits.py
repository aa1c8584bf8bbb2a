"""Issue 14 on a real arm: a KUKA skill whose optimum saturates the elbow limit."""
import json

import pytest

from torchmanifold.experiments import joint_limits as jl

OUTSIDE = ("proj_outside", "geo_outside", "geo_init_outside", "geo_straight_outside",
           "geo_straight_init_outside", "obs_points_outside", "obs_fk_outside")


@pytest.mark.integration
def test_solvers_keep_a_saturating_kuka_skill_within_its_limits():
    # 150 oracle targets (~40 s once, then cached); 17 % of the optima sit on the elbow limit
    row = jl.run_case(False, 150, states=20, queries=5)
    assert row["model"] == "piecewise" and row["faces"] == 1     # the elbow's face: a piece
    assert row["at_limit_fraction"] >= 0.05 and row["at_limit_joints"][3] > 0
    for key in OUTSIDE:
        assert row[key] == 0, key
    assert row["proj_max_violation"] == 0.0
    assert row["idempotence"] <= 1e-8
    assert row["proj_at_limit"] > 0 and row["geo_at_limit"] > 0      # flagged, not hidden
    assert row["scored"] >= 12 and row["median_error"] < 1e-3
    # the same model without limits leaves them (what the issue reported): the limits matter here
    free = jl.run_case(False, 150, states=20, queries=5, bounded=False, oracle=False)
    assert sum(free[key] for key in OUTSIDE) > 0


@pytest.mark.integration
def test_one_smooth_field_on_the_saturating_skill():
    # the same 150 cached targets, faces=False: one field across the kink (within the limits too)
    row = jl.run_case(False, 150, states=20, queries=5, faces=False)
    assert row["model"] == "one field" and row["faces"] == 0
    assert row["proj_outside"] == 0 and row["proj_max_violation"] == 0.0


@pytest.mark.integration
def test_quick_experiment_writes_its_rows(tmp_path):
    rows = jl.main(quick=True, out=tmp_path)
    saved = json.loads((tmp_path / "joint_limits.json").read_text())
    assert [r["skill"] for r in saved] == [r["skill"] for r in rows] == [
        "kuka_min_norm_wide", "kuka_min_norm_wide", "kuka_min_norm_wide", "kuka_min_norm_far"]
    assert [r["model"] for r in saved] == ["piecewise", "one field", "one, no limits", "one field"]
    wide, far = saved[0], saved[3]
    assert wide["proj_outside"] == 0 and wide["idempotence"] <= 1e-8
    assert wide["proj_outside"] == wide["geo_outside"] == wide["obs_points_outside"] == 0
    assert far["at_limit_fraction"] == 0.0 and wide["at_limit_fraction"] >= 0.05
