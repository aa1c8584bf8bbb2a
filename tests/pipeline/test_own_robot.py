"""A user's own robot and skill, from YAML files outside the repository: the issue's planar4 /
reach4 example through ``train.py --config-dir`` and ``plan.py checkpoint=`` (a real CLI run),
the same through ``run(cfg)``, where relative URDF paths resolve, the checkpoint's URDF hash,
and every bad input as a clear error before any oracle work."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold.pipeline import PipelineConfigError
from torchmanifold.pipeline.config import resolve
from torchmanifold.pipeline.plan import run as plan_run
from torchmanifold.pipeline.train import run as train_run
from torchmanifold.robots.registry import robot_from_config
from torchmanifold.skills.config import skill_from_config

from .conftest import REPO, compose_config

PLANAR4 = REPO / "examples" / "planar4.urdf"
ROBOT_YAML = """\
name: planar4
urdf: {urdf}
root: base
tip: tip
"""
SKILL_YAML = """\
name: reach4
robot: planar4
task: {type: position, axes: [x, y]}
cost: {type: joint_quadratic, weights: [1, 1, 1, 1], centre: [0.3, 0.5, 0.5, 0.3]}
targets: {type: box, low: [0.2, 0.25], high: [0.5, 0.6]}
"""
FAST = ["data.progress=false", "callbacks=none", "logger=none"]


def _user_dir(root: Path, urdf: str | None = None, skill: str = SKILL_YAML) -> Path:
    """DIR/robot/planar4.yaml and DIR/skill/reach4.yaml as the issue writes them, the URDF
    copied beside them (outside the repository)."""
    (root / "robot").mkdir(parents=True, exist_ok=True)
    (root / "skill").mkdir(parents=True, exist_ok=True)
    shutil.copy(PLANAR4, root / "planar4.urdf")
    urdf = str(root / "planar4.urdf") if urdf is None else urdf
    (root / "robot" / "planar4.yaml").write_text(ROBOT_YAML.format(urdf=urdf))
    (root / "skill" / "reach4.yaml").write_text(skill)
    return root


def _cfg(name, user, out, *overrides):
    return compose_config(name, ["robot=planar4", "skill=reach4", *overrides], output_dir=out,
                          config_dir=user)


def _oracle_rms(skill, path: torch.Tensor) -> float:
    """RMS over waypoints of ||q − q*(f(q))||: each waypoint against the oracle's optimum for
    the waypoint's own task point. path: (B, T, D)."""
    flat = path.reshape(-1, path.shape[-1]).double()
    sol = skill.solve(skill.task(flat), generator=torch.Generator().manual_seed(0),
                      warn_ties=False)
    assert bool(sol.ok.all())
    return float((flat - sol.q).pow(2).sum(-1).mean().sqrt())


# ------------------------------------------------------------------ the CLI, end to end
@pytest.mark.integration
def test_cli_trains_and_plans_a_user_robot_from_yaml_outside_the_repo(tmp_path):
    user = _user_dir(tmp_path / "my_configs")
    assert REPO not in user.parents
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg",
           "PYTHONPATH": str(REPO)}
    train_dir, plan_dir = tmp_path / "train_run", tmp_path / "plan_run"
    proc = subprocess.run(
        [sys.executable, str(REPO / "train.py"), "--config-dir", str(user), "robot=planar4",
         "skill=reach4", "data.n=120", f"data.cache_dir={tmp_path / 'data'}", "model.d=2",
         "model.num_kernels=10", f"hydra.run.dir={train_dir}", *FAST],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = train_dir / "checkpoints" / "model.pt"
    model = tm.TangentSpaceModel.load(ckpt)
    assert model.dim == 4 and model.d == 2 and model.anchors.shape == (120, 4)
    rcfg, scfg = model.meta["robot_config"], model.meta["skill_config"]
    assert rcfg["name"] == "planar4" and rcfg["urdf_path"] == str((user / "planar4.urdf").resolve())
    assert rcfg["urdf_sha256"] == tm.Robot.from_urdf(PLANAR4, "base", "tip").urdf_sha256
    assert scfg["cost"]["centre"] == [0.3, 0.5, 0.5, 0.3]

    # plan.py with the checkpoint only: no robot, no skill, no --config-dir
    proc = subprocess.run(
        [sys.executable, str(REPO / "plan.py"), f"checkpoint={ckpt}", f"hydra.run.dir={plan_dir}",
         "queries.n=6", "logger=none"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((plan_dir / "summary.json").read_text())
    assert (summary["robot"], summary["skill"], summary["queries"]) == ("planar4", "reach4", 6)
    with np.load(plan_dir / "paths.npz") as f:
        path = torch.from_numpy(f["path"])
    robot = robot_from_config(rcfg)
    skill = skill_from_config(scfg, robot)
    geo = _oracle_rms(skill, path)
    t = torch.linspace(0, 1, path.shape[1], dtype=path.dtype)[None, :, None]
    line = path[:, :1] * (1 - t) + path[:, -1:] * t
    straight = _oracle_rms(skill, line)
    print(f"planar4/reach4: geodesic waypoints {geo:.3e} rad RMS from the oracle's optima, "
          f"straight line {straight:.3e} ({straight / geo:.1f}x)")
    assert geo < 2e-3
    assert straight > 5 * geo


# ------------------------------------------------------------------ run(cfg), composed
@pytest.fixture(scope="module")
def planar4_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("own")
    user = _user_dir(root / "configs")
    cfg = _cfg("train", user, root / "train", "data.n=100", f"data.cache_dir={root / 'data'}",
               *FAST)
    return root, user, train_run(cfg)


def test_composed_run_of_a_user_robot(planar4_run):
    root, user, summary = planar4_run
    assert (summary["robot"], summary["skill"], summary["points"], summary["D"]) == \
        ("planar4", "reach4", 100, 4)
    assert summary["heldout_error"] < 1e-3
    # the skill the pipeline built is the YAML's: its data are optima of that cost
    model = tm.TangentSpaceModel.load(summary["checkpoint"])
    c = torch.tensor([0.3, 0.5, 0.5, 0.3], dtype=torch.float64)
    skill = skill_from_config(model.meta["skill_config"], robot_from_config(
        model.meta["robot_config"]))
    torch.testing.assert_close(skill.cost(model.anchors), (model.anchors - c).pow(2).sum(-1))


def test_plan_rebuilds_the_robot_from_the_checkpoint(planar4_run, tmp_path):
    root, user, summary = planar4_run
    # composed without --config-dir and with the default robot (arm3) in the config: the
    # checkpoint's robot and skill are used
    cfg = compose_config("plan", [f"checkpoint={summary['checkpoint']}", "queries.n=3",
                                  "logger=none", "figure=false"], output_dir=tmp_path / "p")
    out = plan_run(cfg)
    assert (out["robot"], out["skill"], out["D"]) == ("planar4", "reach4", 4)
    # the URDF edited after training: its hash no longer matches -> an error naming both hashes
    urdf = user / "planar4.urdf"
    saved = urdf.read_text()
    try:
        urdf.write_text(saved.replace('xyz="0.25 0 0"', 'xyz="0.26 0 0"', 1))
        with pytest.raises(PipelineConfigError, match=r"robot.urdf_sha256: the URDF .*planar4.urdf "
                                                      r"has SHA-256 .*but the config records"):
            plan_run(compose_config("plan", [f"checkpoint={summary['checkpoint']}"],
                                    output_dir=tmp_path / "q"))
    finally:
        urdf.write_text(saved)
    assert not (tmp_path / "q").exists()


def test_relative_urdf_resolves_beside_the_robot_config(tmp_path, monkeypatch):
    user = _user_dir(tmp_path / "cfgs", urdf="../planar4.urdf")      # DIR/robot/../planar4.urdf
    monkeypatch.chdir(tmp_path)
    res = resolve(_cfg("train", user, tmp_path / "o"), check_reach=False)
    assert res.robot_config["urdf_path"] == str((user / "planar4.urdf").resolve())
    assert res.robot.dof == 4 and res.skill.name == "reach4"
    # not beside the config: the working directory is tried last
    (user / "robot" / "planar4.yaml").write_text(ROBOT_YAML.format(urdf="cfgs/planar4.urdf"))
    res = resolve(_cfg("train", user, tmp_path / "o"), check_reach=False)
    assert res.robot_config["urdf_path"] == str((user / "planar4.urdf").resolve())


def test_robot_default_skill_without_a_defaults_list(tmp_path):
    user = _user_dir(tmp_path / "cfgs")
    (user / "robot" / "planar4.yaml").write_text(
        ROBOT_YAML.format(urdf=user / "planar4.urdf") + "skill: reach4\n")
    cfg = compose_config("train", ["robot=planar4"], config_dir=user)
    assert resolve(cfg, check_reach=False).skill.name == "reach4"


def test_robot_without_a_skill_lists_the_options(tmp_path):
    user = _user_dir(tmp_path / "cfgs")
    cfg = compose_config("train", ["robot=planar4"], output_dir=tmp_path / "o", config_dir=user)
    with pytest.raises(PipelineConfigError, match=r"robot=planar4: no skill chosen and the robot "
                                                  r"config names no default skill.*skill=<name>"
                                                  r"; skill configs on the search path: "
                                                  r"robot=planar4: reach4; robot=arm3: "
                                                  r"arm3_min_norm"):
        train_run(cfg)
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ bad input, before the oracle
def _bad(tmp_path, robot_yaml=None, skill_yaml=SKILL_YAML, overrides=()):
    user = _user_dir(tmp_path / "cfgs", skill=skill_yaml)
    if robot_yaml is not None:
        (user / "robot" / "planar4.yaml").write_text(robot_yaml.format(urdf=user / "planar4.urdf"))
    return _cfg("train", user, tmp_path / "out", f"data.cache_dir={tmp_path / 'data'}", *FAST,
                *overrides)


BAD = [
    (ROBOT_YAML.replace("{urdf}", "/nonexistent/planar4.urdf"), SKILL_YAML,
     r"robot.urdf: URDF file '/nonexistent/planar4.urdf' does not exist"),
    (ROBOT_YAML.replace("tip: tip", "tip: hand"), SKILL_YAML,
     r"robot.tip: 'hand' is not a link of the URDF"),
    (ROBOT_YAML.replace("root: base", "root: world"), SKILL_YAML,
     r"robot.root: 'world' is not a link of the URDF"),
    (ROBOT_YAML + "joints: [j1, j2, elbow]\n", SKILL_YAML,
     r"robot.joints: 'elbow' is not a movable joint"),
    (None, SKILL_YAML.replace("weights: [1, 1, 1, 1]", "weights: [1, 1, 1]"),
     r"skill.cost.weights: expected 4 numbers \(one per joint of robot planar4, D=4\), got 3"),
    (None, SKILL_YAML.replace("centre: [0.3, 0.5, 0.5, 0.3]", "centre: [0.3, 0.5]"),
     r"skill.cost.centre: expected 4 numbers"),
    (None, SKILL_YAML.replace("high: [0.5, 0.6]", "high: [0.2, 0.6]"),
     r"skill.targets: empty or degenerate box: low\[0\] = 0.2 >= high\[0\] = 0.2"),
    (None, SKILL_YAML.replace("type: box", "type: sphere"),
     r"skill.targets.type: unknown type 'sphere'"),
    (None, SKILL_YAML.replace("type: joint_quadratic", "type: energy"),
     r"skill.cost.type: unknown type 'energy'"),
    (None, SKILL_YAML.replace("type: position", "type: velocity"),
     r"skill.task.type: unknown type 'velocity'"),
    (None, SKILL_YAML.replace("robot: planar4", "robot: kuka"),
     r"skill=reach4 is a skill of robot 'kuka', but robot=planar4 was chosen"),
    (None, SKILL_YAML.replace("low: [0.2, 0.25], high: [0.5, 0.6]",
                              "low: [1.5, 1.5], high: [2.0, 2.0]"),
     r"skill.targets: only 0 of 16 probe targets \(0 %\) of skill reach4 are reachable by "
     r"robot planar4"),
]


@pytest.mark.parametrize("robot_yaml, skill_yaml, pattern", BAD)
def test_bad_input_is_named_before_any_data(tmp_path, robot_yaml, skill_yaml, pattern):
    cfg = _bad(tmp_path, robot_yaml, skill_yaml)
    with pytest.raises(PipelineConfigError, match=pattern):
        train_run(cfg)
    assert not (tmp_path / "out").exists() and not (tmp_path / "data").exists()


def test_train_script_prints_a_config_error_and_exits_2(tmp_path, monkeypatch, capsys):
    from .test_cli import _main

    user = _user_dir(tmp_path / "cfgs", skill=SKILL_YAML.replace("weights: [1, 1, 1, 1]",
                                                                 "weights: [1, 1]"))
    err = _main("train", ["--config-dir", str(user), "robot=planar4", "skill=reach4",
                          f"hydra.run.dir={tmp_path / 'run'}", *FAST], monkeypatch, capsys)
    assert err.startswith("train.py: skill.cost.weights: expected 4 numbers")
