import json

import pytest
import torch

from torchmanifold.experiments import table2
from torchmanifold.skills.nao import NaoBalance


def test_random_poses_are_within_the_limits_and_mostly_unstable():
    skill = NaoBalance()
    q = table2.random_poses(skill.robot, 200, torch.Generator().manual_seed(0))
    assert bool(skill.robot.within_limits(q).all())
    # the sanity check of the stability test: random leg poses rarely balance on one foot
    assert float(skill.stable(q).double().mean()) < 0.2


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="trials"):
        table2.main(trials=1, out=tmp_path)
    with pytest.raises(ValueError, match="train_points"):
        table2.main(train_points=10, out=tmp_path)


@pytest.mark.integration
def test_small_run(tmp_path, drawn):
    # 80 balance poses (about a minute of oracle time when not cached), 4 trials
    rows = table2.main(trials=4, train_points=80, out=tmp_path, log=lambda *a: None)
    saved = json.loads((tmp_path / "table2.json").read_text())
    assert [r["case"] for r in saved] == ["oracle", "random", "projection",
                                          "projection_unbounded", "geodesic"]
    for r in saved:
        for key in ("case", "trials", "time_s", "rmse", "stable", "unstable"):
            assert key in r
        assert r["trials"] == 4
    by = {r["case"]: r for r in rows}
    assert by["random"]["stable"] + by["random"]["unstable"] == 4
    assert by["geodesic"]["stable"] + by["geodesic"]["unstable"] == 4 * table2.WAYPOINTS
    assert by["projection"]["rmse"] < 0.1
    assert by["projection"]["stable"] >= 2
    assert by["projection_unbounded"]["rmse"] < 0.2
    assert 0 <= by["projection"]["bounded"] <= 4
    assert (tmp_path / "table2_poses.png").is_file()
    # five trials at most, one panel each: a random pose (grey) and its projection (black),
    # the same skeleton twice
    panels = drawn["table2_poses.png"].axes
    assert [ax.get_title() for ax in panels] == [
        f"trial {i}: random (grey) → projected (black)" for i in range(4)]
    for ax in panels:
        grey = [ln for ln in ax.get_lines() if ln.get_color() == "0.7"]
        black = [ln for ln in ax.get_lines() if ln.get_color() == "k"]
        assert len(grey) == len(black) > 10
