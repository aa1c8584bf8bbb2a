import json

from torchmanifold.experiments import projection_accuracy as pa


def test_small_run_scores_projections_against_the_oracle(tmp_path):
    rows = pa.main(cases=[("arm3_min_norm", 100, 2, 10)], states=20, out=tmp_path)
    saved = json.loads((tmp_path / "projection_accuracy.json").read_text())
    assert len(saved) == len(rows) == 1
    row = saved[0]
    assert row["scored"] >= 10 and row["converged"] == 1.0
    assert row["rmse_vs_oracle"] < 0.01 < row["unprojected_rmse"]
    assert row["reprojection_distance_ratio"] < 1e-3
