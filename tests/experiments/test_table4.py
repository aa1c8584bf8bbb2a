"""Table IV: success counts on quick data sets."""
import json

import pytest

from torchmanifold.experiments import table4
from torchmanifold.experiments._lfd import METHODS, kernels_for, offsets


def test_offsets_are_square_and_cube():
    assert offsets(2).shape == (9, 2) and offsets(3).shape == (27, 3)


def test_methods_and_kernels():
    # "manifold" is the walk along the learnt field; the replay is reported apart as "graph"
    assert METHODS[0] == "manifold" and "graph" in METHODS and "geodesic" in METHODS
    assert kernels_for("pick_place") == 5 and kernels_for("lasa:Snake") == 20


@pytest.fixture(scope="module")
def angle_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("t4")
    rows = table4.main(datasets=["lasa:Angle"], out=out, figures=False, log=lambda *a: None)
    return rows, out


def test_rows_and_counts(angle_rows):
    rows, out = angle_rows
    assert len(rows) == 4 * len(METHODS)
    for r in rows:
        assert {"dataset", "change", "size", "method", "success", "failure",
                "shape_score"} <= set(r)
        assert r["success"] + r["failure"] == 9
        assert 0 <= r["shape_score"]
    assert json.loads((out / "table4.json").read_text())[0]["dataset"] == "lasa:Angle"
    total = table4.overall(rows)
    # Angle is an easy shape: the manifold succeeds everywhere and at least as often as gmr
    assert total["manifold"]["success"] == 36
    assert total["manifold"]["success"] >= total["gmr"]["success"]
    assert total["dmp"]["success"] >= 30
    manifold = [r for r in rows if r["method"] == "manifold"]
    assert max(r["shape_score"] for r in manifold) < 0.04
    assert all(r["d"] == 1 for r in manifold)        # cross-validation finds a curve
    assert all(r["settings"]["kernels"] == 20 for r in manifold)


def test_bad_dataset_name(tmp_path):
    with pytest.raises(ValueError, match="datasets: unknown data set 'lasa:Nope'"):
        table4.main(datasets=["lasa:Nope"], out=tmp_path, figures=False)
    with pytest.raises(ValueError, match="kernels: expected None or an integer >= 2"):
        table4.main(datasets=["lasa:Angle"], out=tmp_path, figures=False, kernels=1)


def test_kernels_override(tmp_path):
    rows = table4.main(datasets=["lasa:Angle"], out=tmp_path, figures=False, kernels=5,
                       log=lambda *a: None)
    assert {r["settings"]["kernels"] for r in rows} == {5}
    # Angle's single bend is within reach of 5 kernels
    assert table4.overall(rows)["manifold"]["percent"] >= 90


@pytest.mark.integration
def test_quick_with_figures(tmp_path, drawn):
    rows = table4.main(quick=True, out=tmp_path, log=lambda *a: None)
    total = table4.overall(rows)
    assert total["manifold"]["percent"] >= 90
    assert total["manifold"]["success"] > total["gmr"]["success"]
    for name in ("table4_pick_place.png", "table4_metric.png", "table4_lasa.png"):
        assert (tmp_path / name).is_file()
    # Figs. 29-31: per method and change, the 27 motions drawn green (success) or orange, as
    # many green as the table counts
    panels = drawn["table4_pick_place.png"].axes
    assert len(panels) == 6
    for ax in panels:
        method, rest = ax.get_title().split(": ")
        change = rest.split(" ")[0]
        green = sum(ln.get_color() == "tab:green" for ln in ax.get_lines())
        orange = sum(ln.get_color() == "tab:orange" for ln in ax.get_lines())
        row = next(r for r in rows if r["dataset"] == "pick_place" and r["method"] == method
                   and r["change"] == change and r["size"] == "large")
        assert rest.endswith(f"{green}/27") and green + orange == 27
        assert green == row["success"]
