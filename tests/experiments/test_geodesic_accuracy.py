import json

import numpy as np
import pytest
import torch

from torchmanifold.experiments import geodesic_accuracy as ga

from .conftest import points


def test_query_regions_are_inside_and_outside_the_training_box():
    import torchmanifold as tm

    skill = tm.load_skill("arm3_min_norm")
    g = torch.Generator().manual_seed(0)
    inside = ga.sample_targets(skill, "interpolation", 200, g)
    outside = ga.sample_targets(skill, "extrapolation", 200, g)
    box = ((0.1, 0.1), (0.6, 0.7))
    assert bool(ga._inside(inside, *box).all())
    assert not bool(ga._inside(outside, *box).any())
    assert float(outside.norm(dim=1).max()) <= 0.95


def test_small_run_writes_rows_with_the_design_keys(tmp_path, monkeypatch, drawn):
    monkeypatch.setitem(ga.FULL, "arm3_min_norm",
                        ga.SkillSetup("arm3_min_norm", 100, (2,), 10, 1, 3, True))
    monkeypatch.setattr(ga, "QUICK_QUERIES", 3)
    rows = ga.main(quick=True, skills=["arm3_min_norm"], num_points=6, out=tmp_path)
    saved = json.loads((tmp_path / "geodesic_accuracy.json").read_text())
    assert len(saved) == len(rows) == 4
    for row in saved:
        for key in ("skill", "case", "method", "rmse_median", "rmse_mean", "rmse_std", "time_s"):
            assert key in row
    geo = {r["case"]: r for r in saved if r["method"] == "geodesic"}
    line = {r["case"]: r for r in saved if r["method"] == "straight_line"}
    # interpolating geodesics stay far closer to the oracle's manifold than the straight line
    assert geo["interpolation"]["rmse_median"] < 0.5 * line["interpolation"]["rmse_median"]
    assert geo["interpolation"]["converged"] == 1.0
    for name in ("geodesic_accuracy_rmse.png", "geodesic_accuracy_time.png",
                 "geodesic_accuracy_paths_arm3_min_norm.png"):
        assert (tmp_path / name).is_file()
    # Fig. 9(c): the bars are the rows' trial RMSEs, geodesic beside straight line per case
    (ax,) = drawn["geodesic_accuracy_rmse.png"].axes
    heights = [b.get_height() for b in ax.patches]
    expected = [next(r["trial_rmse_mean"] for r in saved if r["case"] == case
                     and r["method"] == method) for case in ga.CASES
                for method in ("geodesic", "straight_line")]
    assert heights == pytest.approx(expected, rel=1e-12)
    # Fig. 9(d): per geodesic row, its time alone, batched and the oracle's
    (ax,) = drawn["geodesic_accuracy_time.png"].axes
    rows_geo = [r for r in saved if r["method"] == "geodesic"]
    expected = [r[key] for key in ("single_time_s", "time_s", "oracle_time_s") for r in rows_geo]
    assert [b.get_height() for b in ax.patches] == pytest.approx(expected, rel=1e-12)
    # Fig. 9(a)/(b): each geodesic beside the straight line between the same two states
    for ax in drawn["geodesic_accuracy_paths_arm3_min_norm.png"].axes:
        geodesics = [points(ln) for ln in ax.get_lines() if ln.get_linestyle() == "-"]
        straight = [points(ln) for ln in ax.get_lines() if ln.get_linestyle() == "--"]
        assert len(geodesics) == len(straight) == 3                   # QUICK_QUERIES
        for g, s in zip(geodesics, straight):
            assert len(g) == len(s) == 6                              # num_points
            np.testing.assert_allclose(g[[0, -1]], s[[0, -1]], atol=1e-9)
            assert np.abs(g - s).max() > 1e-6                         # ... but a different path
