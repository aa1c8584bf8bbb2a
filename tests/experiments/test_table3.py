"""Table III: training and generation times."""
import json
import types

import numpy as np
import pytest

from torchmanifold.experiments import table3


def test_rows(tmp_path):
    rows = table3.main(datasets=["pick_place"], repeat=1, out=tmp_path, log=lambda *a: None)
    assert [r["method"] for r in rows] == ["manifold", "gmr", "dmp"]
    for r in rows:
        assert r["dataset"] == "pick_place"
        assert r["kernels"] == (10 if r["method"] == "dmp" else 5)
        assert r["train_time_s"] > 0 and r["generation_time_s"] > 0
        assert r["trajectories"] == 27                     # the 3^3 offsets of the large change
    assert rows[0]["d"] == 1 and rows[0]["cv_time_s"] > 0
    # the results file holds exactly these rows
    assert json.loads((tmp_path / "table3.json").read_text()) == json.loads(json.dumps(rows))


def test_generation_time_is_the_best_batch_per_motion(monkeypatch):
    """Planted timings: each method's batch takes 3, 1, 2 s in turn; the row keeps the best
    batch (1 s) and divides it by the number of motions."""
    prep = types.SimpleNamespace(
        model=types.SimpleNamespace(num_kernels=7, d=2), dmp=types.SimpleNamespace(
            settings=types.SimpleNamespace(n_weights_per_dim=4)),
        train_seconds={"manifold": 0.5, "gmr": 0.25, "dmp": 0.125, "manifold_cv": 2.0})
    starts = np.zeros((4, 2))
    times = iter([3.0, 1.0, 2.0] * 3)
    calls = []

    def generate(p, method, change, s, g):
        assert p is prep and change == "start" and s is starts
        calls.append(method)
        return None, next(times)

    monkeypatch.setattr(table3, "prepare", lambda name, seed=0: prep)
    monkeypatch.setattr(table3, "queries", lambda p, change, size: (starts, starts + 1))
    monkeypatch.setattr(table3, "generate", generate)
    rows = table3.run_dataset("planted", repeat=3)
    assert calls == ["manifold"] * 3 + ["gmr"] * 3 + ["dmp"] * 3
    assert [(r["method"], r["kernels"], r["train_time_s"]) for r in rows] == [
        ("manifold", 7, 0.5), ("gmr", 7, 0.25), ("dmp", 4, 0.125)]
    for r in rows:
        assert r["batch_time_s"] == 1.0 and r["generation_time_s"] == 0.25
        assert r["trajectories"] == 4
    assert rows[0]["cv_time_s"] == 2.0 and rows[0]["d"] == 2


def test_means_over_datasets():
    rows = [{"dataset": "a", "method": m, "kernels": 5, "train_time_s": 1.0 * (i + 1),
             "generation_time_s": 0.1, "batch_time_s": 2.7} for i, m in enumerate(table3.METHODS)]
    rows += [{"dataset": "b", "method": m, "kernels": 20, "train_time_s": 3.0 * (i + 1),
              "generation_time_s": 0.3, "batch_time_s": 2.7} for i, m in enumerate(table3.METHODS)]
    out = table3.means(rows)
    assert [r["method"] for r in out] == list(table3.METHODS)
    for i, r in enumerate(out):
        assert r["dataset"] == "mean of 2" and r["kernels"] == "5/20"
        assert r["train_time_s"] == pytest.approx(2.0 * (i + 1))
        assert r["generation_time_s"] == pytest.approx(0.2)
        assert r["batch_time_s"] == pytest.approx(2.7)


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="repeat"):
        table3.main(datasets=["pick_place"], repeat=0, out=tmp_path)
    with pytest.raises(ValueError, match="datasets"):
        table3.main(datasets=["icub"], out=tmp_path)
