"""Table III: training and generation times."""
import pytest

from torchmanifold.experiments import table3


def test_rows(tmp_path):
    rows = table3.main(datasets=["pick_place"], repeat=1, out=tmp_path, log=lambda *a: None)
    assert [r["method"] for r in rows] == ["manifold", "gmr", "dmp"]
    for r in rows:
        assert r["dataset"] == "pick_place"
        assert r["kernels"] == (10 if r["method"] == "dmp" else 5)
        assert r["train_time_s"] > 0 and r["generation_time_s"] > 0
        assert r["trajectories"] == 27
        assert r["batch_time_s"] == pytest.approx(27 * r["generation_time_s"])
    assert rows[0]["d"] == 1 and rows[0]["cv_time_s"] > 0
    assert (tmp_path / "table3.json").is_file()


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="repeat"):
        table3.main(datasets=["pick_place"], repeat=0, out=tmp_path)
    with pytest.raises(ValueError, match="datasets"):
        table3.main(datasets=["icub"], out=tmp_path)
