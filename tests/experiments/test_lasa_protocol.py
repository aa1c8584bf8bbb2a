"""The LASA protocol study: metrics on hand-computed cases, the study's files, arrival."""
import csv
import json
import math

import numpy as np
import pytest

from torchmanifold.experiments import _lasa_metrics as metrics
from torchmanifold.experiments import lasa_protocol
from torchmanifold.experiments._lasa_methods import METHODS, Fitted

pytest.importorskip("similaritymeasures")


def test_shape_metrics_of_parallel_lines():
    """Two parallel segments h apart, each 10 long: every aligned pair is h apart."""
    h = 0.5
    a = np.stack([np.linspace(0.0, 10.0, 7), np.zeros(7)], 1)
    b = np.stack([np.linspace(0.0, 10.0, 13), np.full(13, h)], 1)
    out = metrics.shape_metrics(a, b)
    assert out["dtw"] == pytest.approx(metrics.RESAMPLE * h)
    assert out["dtw_per_point"] == pytest.approx(h)
    assert out["frechet"] == pytest.approx(h)
    assert out["area"] == pytest.approx(10.0 * h)


def test_frechet_and_dtw_of_a_detour():
    """A detour of height 2 in the middle of a line: Fréchet is the detour's height."""
    line = np.stack([np.linspace(0.0, 4.0, 41), np.zeros(41)], 1)
    detour = np.array([[0.0, 0.0], [2.0, 2.0], [4.0, 0.0]])
    out = metrics.shape_metrics(detour, line)
    assert out["frechet"] == pytest.approx(2.0, rel=2e-2)
    assert out["area"] == pytest.approx(4.0, rel=1e-2)        # the triangle 4 × 2 / 2
    assert 0.5 < out["dtw_per_point"] < 2.0


def test_velocity_rmse_hand_case():
    """Reference: x = t on 0..10 s (dt 1). Reproduction: twice as fast, at rest from t = 5.
    Central differences: 2 on 0..4 s, 1 at 5 s, 0 after; against 1: squares 5 + 0 + 5."""
    ref = np.stack([np.arange(11.0), np.zeros(11)], 1)
    times = np.array([0.0, 5.0])
    pos = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert metrics.velocity_rmse(times, pos, ref, 1.0) == pytest.approx(math.sqrt(10 / 11))
    # the same motion at the same speed: no error
    assert metrics.velocity_rmse(np.arange(11.0), ref, ref, 1.0) == pytest.approx(0.0, abs=1e-12)
    full = metrics.reproduction_metrics(times, pos, ref, 1.0, np.array([10.0, 0.0]))
    assert full["end_error"] == 0.0 and full["dtw_per_point"] == pytest.approx(0.0, abs=1e-12)


FAST = tuple(m for m in METHODS if m != "gmr")      # gmr's rollouts: test_state_gmr_rollout


def test_study_on_two_shapes_writes_its_files(tmp_path, drawn):
    result = lasa_protocol.main(quick=True, out=tmp_path, log=lambda *a: None, methods=FAST)
    with open(tmp_path / "lasa_protocol.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * len(FAST) * 2                          # shapes × methods × protocols
    assert {(r["shape"], r["method"], r["protocol"]) for r in rows} == {
        (s, m, p) for s in lasa_protocol.QUICK for m in FAST for p in lasa_protocol.PROTOCOLS}
    for r in rows:
        for k in (*lasa_protocol.METRICS, "fit_s", "generation_s"):
            assert math.isfinite(float(r[k])) and float(r[k]) >= 0
        assert int(r["reproductions"]) == (3 if r["protocol"] == "heldout" else 7)
    on_disk = json.loads((tmp_path / "lasa_protocol.json").read_text())
    assert on_disk["shapes"] == 2 and on_disk["settings"]["shapes"] == lasa_protocol.QUICK
    for protocol, per in on_disk["protocols"].items():
        assert sum(v["wins_dtw_per_point"] for v in per.values()) == 2
        frechet = [float(r["frechet"]) for r in rows
                   if r["protocol"] == protocol and r["method"] == "manifold"]
        assert per["manifold"]["median_frechet"] == pytest.approx(np.median(frechet))
    # the manifold planner arrives from every start and stays bounded
    arrival = on_disk["arrival"]["manifold"]
    assert {k: v["n"] for k, v in arrival.items()} == {"demo": 14, "ood": 72, "push": 6}
    for v in arrival.values():
        assert v["arrived"] == 1.0 and v["bounded"] == 1.0
    assert result["arrival"] == on_disk["arrival"]
    # one grid figure per protocol, a panel per shape and a legend naming every method
    for protocol in lasa_protocol.PROTOCOLS:
        fig = drawn[f"lasa_protocol_{protocol}.png"]
        titled = [ax for ax in fig.axes if ax.get_title()]
        assert [ax.get_title() for ax in titled] == lasa_protocol.QUICK
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        assert set(FAST) <= set(labels)
        # every method draws a reproduction per test start
        assert len(titled[0].get_lines()) == 7 + len(FAST) * (
            3 if protocol == "heldout" else 7)


def test_state_gmr_and_every_method_reproduce_timed_motions():
    import torchmanifold as tm

    skill = tm.load_skill("lasa:Angle")
    demos = skill.demonstrations.numpy()
    for m in METHODS:
        rep = Fitted(m, demos[:4], skill.dt, skill.extent, quick=True).reproduce(demos[4:, 0])
        assert rep.positions.shape[0] == 3 and rep.times.shape == rep.positions.shape[:2]
        assert np.allclose(rep.positions[:, 0], demos[4:, 0], atol=1e-2)  # from the starts (mm)
        assert (np.diff(rep.times, axis=1) >= 0).all() and (rep.times[:, 0] == 0).all()
        assert rep.seconds > 0
        assert (rep.reason is not None) == m.startswith("manifold")
    with pytest.raises(ValueError, match="method"):
        Fitted("lwpr", demos[:4], skill.dt, skill.extent)


def test_unknown_shape_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="shapes"):
        lasa_protocol.main(shapes=["Circle"], out=tmp_path, log=lambda *a: None)


@pytest.mark.integration
@pytest.mark.parametrize("method", ["manifold", "manifold_blend"])
@pytest.mark.parametrize("shape", __import__("torchmanifold").skills.lasa.shapes())
def test_every_shape_arrives_from_every_start(shape, method):
    """Demonstration starts, 36 out-of-distribution starts and 3 pushed states: every motion of
    the manifold planner ends within 1 mm of the goal and stays bounded; blended, every walk of
    every motion arrives itself (no failure reason: the walks kept to their demonstration
    follow it where the learnt tangent is off it)."""
    import torchmanifold as tm

    skill = tm.load_skill(f"lasa:{shape}")
    demos = skill.demonstrations.numpy()
    fitted = Fitted(method, demos, skill.dt, skill.extent)
    data = demos.reshape(-1, 2)
    for starts in (demos[:, 0], lasa_protocol.ood_starts(data, skill.extent),
                   lasa_protocol.pushed_starts(fitted, demos, skill.extent, 0)):
        out = lasa_protocol.arrival(fitted, starts, data, skill.extent)
        assert out["arrived"] == out["n"] and out["bounded"] == out["n"], out
        if method == "manifold_blend":
            assert out["reasons"] == {"arrived": out["n"]}, out
