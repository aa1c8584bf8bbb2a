import json

import numpy as np
import torch

from torchmanifold.experiments import _true_distance as truth
from torchmanifold.experiments import manifold_metric as mm

from .conftest import points


def test_true_distance_of_surface_points_and_offsets(arm3_data):
    _, pool, _ = arm3_data
    surface = truth.true_surface(pool.q, 3)
    points, normals, border, _ = surface
    inner = points[~border][::97]
    dist, interior, _ = truth.true_distance(inner, surface)
    assert float(dist.max()) < 1e-12 and bool(interior.all())
    off = inner + 0.05 * normals[~border][::97]          # along the normal: distance 0.05
    dist, _, _ = truth.true_distance(off, surface)
    assert torch.allclose(dist, torch.full_like(dist, 0.05), atol=2e-3)


def test_small_run_writes_rows_and_figures(tmp_path, drawn):
    s = mm.Settings(grid=9, upsample=3, states=16, paths_drawn=8)
    rows = mm.main(out=tmp_path, settings=s)
    saved = json.loads((tmp_path / "manifold_metric.json").read_text())
    assert len(saved) == len(rows) == 3
    metric = {r["metric"]: r for r in saved if "metric" in r}
    for r in metric.values():
        for key in ("grid_points", "time_s", "corr_with_true_distance", "corr_near_manifold",
                    "at_training_max"):
            assert key in r
        assert r["grid_points"] == 9 ** 3
    # the manifold metric vanishes on the training states; the naive one does not
    assert metric["manifold"]["at_training_max"] < 1e-6
    assert metric["centre"]["at_training_mean"] > 0.05
    # it tracks the true distance to the oracle's solutions, better than the naive metric,
    # above all near the manifold, where the naive metric breaks down (Fig. 7)
    assert metric["manifold"]["corr_with_true_distance"] > 0.99
    assert (metric["manifold"]["corr_with_true_distance"]
            > metric["centre"]["corr_with_true_distance"])
    assert metric["manifold"]["corr_near_manifold"] > metric["centre"]["corr_near_manifold"] + 0.3
    assert metric["manifold"]["mean_abs_error"] < 0.01
    proj = next(r for r in saved if r.get("case") == "projection")
    assert proj["states"] == 16 and proj["converged"] == 1.0
    assert proj["rmse_vs_oracle"] < 0.01            # projections land on the oracle's manifold
    assert proj["in_task_region"] + proj["outside_task_region"] == 16
    for name in ("manifold_metric_volume.png", "manifold_metric_projections.png"):
        assert (tmp_path / name).is_file()
    # Fig. 12: per view, the 8 drawn states, a segment from each to its projection, and the
    # on-manifold path from a training state that ends at that projection
    fig = drawn["manifold_metric_projections.png"]
    views, hist = fig.axes[:2], fig.axes[2]
    for ax in views:
        segments = [points(ln) for ln in ax.get_lines() if ln.get_color() == "0.3"]
        paths = [points(ln) for ln in ax.get_lines() if ln.get_color() == "tab:blue"]
        assert len(segments) == len(paths) == 8
        for seg, path in zip(segments, paths):
            assert seg.shape == (2, 3) and len(path) > 2
            np.testing.assert_allclose(path[-1], seg[1], atol=1e-9)
    # the histogram counts every converged projection once
    assert sum(p.get_height() for p in hist.patches) == proj["states"] * proj["converged"]
