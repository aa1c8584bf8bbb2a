import json

from torchmanifold.experiments import table1

KEYS = ("robot", "method", "perturbed", "cost_mean", "cost_std")
KUKA_KEYS = ("j1_mean", "j1_std", "j2_mean", "j2_std", "max_tilt")


def test_small_run_writes_rows_with_the_design_keys(tmp_path, monkeypatch):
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
    for name in ("table1_arm3.png", "table1_kuka.png"):
        assert (tmp_path / name).stat().st_size > 0
