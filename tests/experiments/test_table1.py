import json

import numpy as np

from torchmanifold.experiments import table1

from .conftest import lines_by_label, points

KEYS = ("robot", "method", "perturbed", "cost_mean", "cost_std")
KUKA_KEYS = ("j1_mean", "j1_std", "j2_mean", "j2_std", "max_tilt")


def test_small_run_writes_rows_with_the_design_keys(tmp_path, monkeypatch, drawn):
    monkeypatch.setitem(table1.FULL, "kuka", table1.RobotSetup("kuka", "kuka_tray", 100, (3,),
                                                               20, 0.5))
    rows = table1.main(quick=True, robots=["arm3", "kuka"], trials=2, excess_samples=1,
                       out=tmp_path, log=lambda *a: None, dt=0.005)
    saved = json.loads((tmp_path / "table1.json").read_text())
    assert len(saved) == len(rows) == 8
    cells = {(r["robot"], r["method"], r["perturbed"]) for r in saved}
    assert cells == {(rb, m, p) for rb in ("arm3", "kuka") for m in ("manifold", "naive")
                     for p in (False, True)}
    for row in saved:
        for key in KEYS + (KUKA_KEYS if row["robot"] == "kuka" else ()):
            assert key in row and row[key] is not None, (key, row)
        assert row["cost_mean"] > 0 and row["reached"] == 1.0
        assert row["settings"]["quick"] is True
        if row["method"] == "manifold":
            # on the learnt manifold the cost sits at the oracle's optimum
            assert row["excess_mean"] < 1e-3
    for name, dims in (("table1_arm3.png", 2), ("table1_kuka.png", 3)):
        assert (tmp_path / name).is_file()
        check_trial_figure(drawn[name], dims)


def check_trial_figure(fig, dims: int):
    """Figs. 13/15 draw one perturbed trial in task space, and the drawn pieces fit together:
    the plan and the execution start at the start; the push joins the execution to the pushed
    state; the replanned path runs from the projection to the plan's goal, where the execution
    ends."""
    ax = fig.axes[0]
    by = lines_by_label(ax)
    assert set(by) == {"initial geodesic plan", "executed (manifold)", "perturbation",
                       "replanned from the projection", "naive (quintic) after it", "projection"}
    marker = {ln.get_marker(): points(ln) for ln in ax.get_lines() if ln.get_marker() in "*s^"}
    plan, before = points(by["initial geodesic plan"]), points(by["executed (manifold)"])
    push, replan = points(by["perturbation"]), points(by["replanned from the projection"])
    after = next(points(ln) for ln in ax.get_lines() if ln.get_label().startswith("_")
                 and ln.get_linestyle() == "-" and ln.get_color() == "r" and len(points(ln)) > 2)
    assert plan.shape[1] == dims and len(plan) > 2
    np.testing.assert_allclose(before[0], plan[0], atol=1e-9)         # both start at the start
    np.testing.assert_allclose(marker["s"][0], plan[0], atol=1e-12)
    np.testing.assert_allclose(marker["^"][0], plan[-1], atol=1e-12)
    np.testing.assert_allclose(push[0], before[-1], atol=1e-12)       # the push starts there
    np.testing.assert_allclose(push[1], marker["*"][0], atol=1e-12)   # ... and ends pushed
    np.testing.assert_allclose(replan[0], points(by["projection"])[0], atol=1e-6)
    np.testing.assert_allclose(replan[-1], plan[-1], atol=1e-6)       # the same goal
    assert np.linalg.norm(after[-1] - plan[-1]) < 0.01                # the trial reached it
    if dims == 3:                                                     # joints beside (KUKA)
        assert len(fig.axes[1].get_lines()) == 2 * 7 + 1
