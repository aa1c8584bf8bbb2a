"""The planning entry point: plan.yaml composition, the three query modes, training first when
there is no checkpoint, clear errors, the files written (paths.npz, summary.json, paths.png,
TensorBoard) and ``python plan.py`` itself."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import torchmanifold as tm
from torchmanifold.pipeline import PipelineConfigError, geodesic_figure
from torchmanifold.pipeline.plan import build_queries, query_spec, run

from .conftest import REPO, SMALL_TRAIN, compose_config, png_drawn

SKILL = "arm3_min_norm"


def _plan_cfg(out, checkpoint, *overrides):
    ckpt = "null" if checkpoint is None else str(checkpoint)
    return compose_config("plan", [f"checkpoint={ckpt}", *overrides], output_dir=out)


def _load(out: Path):
    with np.load(out / "paths.npz") as f:
        arrays = {k: f[k] for k in f.files}
    return arrays, json.loads((out / "summary.json").read_text())


def _points(line) -> np.ndarray:
    """(n, 2) or (n, 3) vertices of a drawn line."""
    data = line.get_data_3d() if hasattr(line, "get_data_3d") else line.get_data()
    return np.stack(data, 1).astype(float)



def _no_temporary_files(out: Path):
    return not [p for p in out.rglob(".*") if p.name.endswith(".tmp")]


# ------------------------------------------------------------------ composition
def test_plan_config_extends_train():
    for overrides in ([], ["robot=kuka"], ["experiment=kuka"], ["skill=arm3_weighted"]):
        plan, train = compose_config("plan", overrides), compose_config("train", overrides)
        for key in ("robot", "skill", "model", "trainer", "data", "seed"):
            assert plan.get(key) == train.get(key), (overrides, key)
    cfg = compose_config("plan")
    assert cfg.task_name == "plan" and cfg.checkpoint is None and cfg.num_points == 20
    assert cfg.queries.mode == "random" and cfg.queries.n == 10 and cfg.queries.seed == 0
    assert "tensorboard" in cfg.logger


# ------------------------------------------------------------------ random queries
@pytest.fixture(scope="module")
def random_plan(arm3_checkpoint, tmp_path_factory):
    out = tmp_path_factory.mktemp("plan_random")
    cfg = _plan_cfg(out, arm3_checkpoint, "queries.n=5", "num_points=12", "time_samples=9")
    return out, run(cfg)


def test_random_plan_writes_consistent_files(random_plan, arm3_checkpoint):
    out, summary = random_plan
    for name in ("paths.npz", "summary.json", "paths.png"):
        assert (out / name).is_file(), name
    assert png_drawn(out / "paths.png")
    assert _no_temporary_files(out)
    a, s = _load(out)
    b, t, dim, m = 5, 12, 3, 2
    shapes = {"path": (b, t, dim), "initial": (b, t, dim), "start": (b, dim), "goal": (b, dim),
              "task_path": (b, t, m), "start_target": (b, m), "goal_target": (b, m),
              "length": (b,), "converged": (b,), "iterations": (b,), "manifold_error": (b,),
              "support_distance": (b,), "extrapolation": (b,), "at_limit": (b,), "duration": (b,),
              "times": (b, 9), "traj_states": (b, 9, dim), "traj_velocities": (b, 9, dim)}
    for key, shape in shapes.items():
        assert a[key].shape == shape, key
    # exact endpoints; the start/goal states are oracle solutions of the sampled targets
    assert np.array_equal(a["path"][:, 0], a["start"]) and np.array_equal(a["path"][:, -1],
                                                                          a["goal"])
    np.testing.assert_allclose(a["task_path"][:, 0], a["start_target"], atol=1e-6)
    np.testing.assert_allclose(a["task_path"][:, -1], a["goal_target"], atol=1e-6)
    skill = tm.load_skill(SKILL)
    task = skill.task(torch.from_numpy(a["path"].reshape(-1, dim))).numpy().reshape(b, t, m)
    np.testing.assert_allclose(a["task_path"], task, atol=1e-12)
    assert not np.allclose(a["start"], a["goal"])
    # planned on the learnt manifold, within the data
    assert a["converged"].all() and not a["extrapolation"].any()
    assert (a["manifold_error"] < 0.05).all()
    lengths = np.linalg.norm(np.diff(a["path"], axis=1), axis=-1).sum(-1)
    np.testing.assert_allclose(a["length"], lengths, rtol=1e-12)
    assert (a["length"] >= np.linalg.norm(a["goal"] - a["start"], axis=-1) - 1e-12).all()
    # the time parameterisation starts and ends at rest at the endpoints
    np.testing.assert_allclose(a["times"][:, -1], 2.0)
    np.testing.assert_allclose(a["traj_states"][:, 0], a["start"], atol=1e-12)
    np.testing.assert_allclose(a["traj_states"][:, -1], a["goal"], atol=1e-12)
    assert np.abs(a["traj_velocities"][:, [0, -1]]).max() < 1e-12
    # the summary (returned and written) describes these arrays
    assert s == json.loads(json.dumps(s)) and s["queries"] == summary["queries"] == b
    assert (s["robot"], s["skill"], s["mode"], s["num_points"], s["D"], s["d"]) == \
        ("arm3", SKILL, "random", t, dim, 2)
    assert s["converged"] == int(a["converged"].sum()) and s["converged_fraction"] == 1.0
    assert s["extrapolated"] == int(a["extrapolation"].sum())
    on_limit = ((a["path"] <= tm.load_robot("arm3").lower.numpy() + 1e-9)
                | (a["path"] >= tm.load_robot("arm3").upper.numpy() - 1e-9)).any((1, 2))
    assert np.array_equal(a["at_limit"], on_limit) and s["at_limit"] == int(on_limit.sum())
    assert math.isclose(s["length_mean"], float(a["length"].mean()), rel_tol=1e-12)
    assert math.isclose(s["length_median"], float(np.median(a["length"])), rel_tol=1e-12)
    assert s["iterations_max"] == int(a["iterations"].max())
    assert s["planning_seconds"] > 0 and s["seconds"] >= s["planning_seconds"]
    assert s["settings"]["num_points"] == t and s["settings"]["init"] == "algorithm1"
    assert Path(s["checkpoint"]) == arm3_checkpoint and s["trained"] is False
    assert s["files"]["figure"] == str(out / "paths.png")


def test_random_plan_logs_to_tensorboard(random_plan):
    out, summary = random_plan
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = acc.Tags()
    assert "geodesics" in tags["images"]
    for key in ("length_mean", "converged_fraction", "planning_seconds"):
        assert f"eval/{key}" in tags["scalars"], key
    assert abs(acc.Scalars("eval/length_mean")[-1].value - summary["length_mean"]) < 1e-6


def test_random_queries_are_seeded():
    skill = tm.load_skill(SKILL)
    spec = query_spec(compose_config("plan", ["queries.n=3", "queries.seed=7"]), skill)
    one, two = build_queries(skill, spec), build_queries(skill, spec)
    assert torch.equal(one["start"], two["start"]) and torch.equal(one["goal"], two["goal"])
    other = build_queries(skill, query_spec(compose_config("plan", ["queries.n=3"]), skill))
    assert not torch.equal(one["start"], other["start"])


# ------------------------------------------------------------------ targets and states
def test_targets_mode_reaches_the_targets(arm3_checkpoint, tmp_path):
    start, goal = [[0.3, 0.3], [0.45, 0.5]], [[0.5, 0.6], [0.2, 0.2]]
    cfg = _plan_cfg(tmp_path, arm3_checkpoint, "queries.mode=targets", f"queries.start={start}",
                    f"queries.goal={goal}", "logger=none", "figure=false", "duration=null")
    summary = run(cfg)
    a, s = _load(tmp_path)
    assert s["mode"] == "targets" and s["queries"] == 2 and summary["converged"] == 2
    assert a["path"].shape == (2, 20, 3) and "times" not in a
    assert not (tmp_path / "paths.png").exists()
    np.testing.assert_allclose(a["start_target"], start)
    np.testing.assert_allclose(a["task_path"][:, 0], start, atol=1e-6)
    np.testing.assert_allclose(a["task_path"][:, -1], goal, atol=1e-6)
    skill = tm.load_skill(SKILL)
    np.testing.assert_allclose(skill.task(torch.from_numpy(a["start"])).numpy(), start,
                               atol=1e-6)


def test_states_mode_plans_between_the_given_states(arm3_checkpoint, tmp_path):
    anchors = tm.TangentSpaceModel.load(arm3_checkpoint).anchors
    start, goal = anchors[[0, 5]].tolist(), anchors[[11, 17]].tolist()
    cfg = _plan_cfg(tmp_path, arm3_checkpoint, "queries.mode=states", f"queries.start={start}",
                    f"queries.goal={goal}", "logger=none", "num_points=8")
    run(cfg)
    a, s = _load(tmp_path)
    assert a["path"].shape == (2, 8, 3) and "start_target" not in a
    np.testing.assert_array_equal(a["start"], np.array(start))
    np.testing.assert_array_equal(a["path"][:, -1], np.array(goal))
    skill = tm.load_skill(SKILL)
    np.testing.assert_allclose(a["task_path"][:, 0],
                               skill.task(torch.tensor(start, dtype=torch.float64)).numpy(),
                               atol=1e-12)
    assert s["mode"] == "states" and s["converged"] == 2 and s["seeds"] is None
    # one query given as a flat list is B = 1
    cfg = _plan_cfg(tmp_path, arm3_checkpoint, "queries.mode=states",
                    f"queries.start={start[0]}", f"queries.goal={goal[0]}", "logger=none",
                    "figure=false")
    assert run(cfg)["queries"] == 1


# ------------------------------------------------------------------ training first
def test_missing_checkpoint_trains_one_first(tmp_path):
    cfg = _plan_cfg(tmp_path, None, *SMALL_TRAIN, "logger=none", "queries.n=2",
                    "figure=false")
    summary = run(cfg)
    ckpt = tmp_path / "train" / "checkpoints" / "model.pt"
    assert summary["trained"] and Path(summary["checkpoint"]) == ckpt and ckpt.is_file()
    model = tm.TangentSpaceModel.load(ckpt)
    assert model.meta["skill"] == SKILL and model.anchors.shape == (60, 3)
    assert "queries" not in model.meta["config"]          # the training run's own config
    assert summary["converged"] == 2 and summary["train"]["heldout_error"] < 0.1
    assert (tmp_path / "paths.npz").is_file() and (tmp_path / "summary.json").is_file()


# ------------------------------------------------------------------ errors
def _expect_error(out: Path, cfg, pattern: str):
    with pytest.raises(PipelineConfigError, match=pattern):
        run(cfg)
    assert not (out / "paths.npz").exists() and not (out / "summary.json").exists()


def test_bad_checkpoints(arm3_checkpoint, tmp_path):
    out = tmp_path / "out"
    _expect_error(out, _plan_cfg(out, tmp_path / "nope.pt"),
                  r"checkpoint=.*nope\.pt: no checkpoint file.*checkpoint=null")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    _expect_error(out, _plan_cfg(out, garbage, "logger=none"),
                  r"checkpoint=.*garbage\.pt: the file cannot be read: it is not a torch file "
                  r"\(damaged, or another format\)")
    # a checkpoint from before the configs were stored in it: checked against the configured
    # skill as before (a model of another skill of the same robot)
    model = tm.TangentSpaceModel.load(arm3_checkpoint)
    del model.meta["robot_config"], model.meta["skill_config"]
    model.meta["skill"] = "arm3_weighted"
    other = model.save(tmp_path / "weighted.pt")
    _expect_error(out, _plan_cfg(out, other, "logger=none"),
                  r"skill 'arm3_weighted' \(robot 'arm3', D=3\).*skill=arm3_min_norm "
                  r"\(robot=arm3, D=3\).*robot=arm3 skill=arm3_weighted")
    # the old arm3 model for the KUKA skill: robot and D differ
    model.meta["skill"] = "arm3_min_norm"
    old = model.save(tmp_path / "old.pt")
    _expect_error(out, _plan_cfg(out, old, "robot=kuka", "logger=none"),
                  r"skill 'arm3_min_norm' \(robot 'arm3', D=3\).*skill=kuka_tray "
                  r"\(robot=kuka, D=7\)")
    # ... and an old checkpoint of the configured skill still plans
    cfg = _plan_cfg(tmp_path / "ok1", old, "logger=none", "queries.n=1", "figure=false",
                    "duration=null")
    assert run(cfg)["skill"] == SKILL
    # a checkpoint with its configs: robot= / skill= that contradict it are errors naming both
    _expect_error(out, _plan_cfg(out, arm3_checkpoint, "robot=kuka", "logger=none"),
                  r"robot=kuka contradicts checkpoint=.*model.pt: the model was trained on robot "
                  r"'arm3' \(robot 'arm3', skill 'arm3_min_norm'\), the command line asks for "
                  r"robot 'kuka'")
    _expect_error(out, _plan_cfg(out, arm3_checkpoint, "skill=arm3_weighted", "logger=none"),
                  r"skill=arm3_weighted contradicts checkpoint=.*trained on skill "
                  r"'arm3_min_norm'.*asks for skill 'arm3_weighted'")
    # naming the checkpoint's own robot and skill is fine
    cfg = _plan_cfg(tmp_path / "ok2", arm3_checkpoint, "robot=arm3", "skill=arm3_min_norm",
                    "logger=none", "queries.n=1", "figure=false", "duration=null")
    assert run(cfg)["skill"] == SKILL
    # a run directory is accepted in place of its checkpoint
    cfg = _plan_cfg(out, arm3_checkpoint.parent.parent, "logger=none", "queries.n=1",
                    "figure=false", "duration=null")
    assert Path(run(cfg)["checkpoint"]) == arm3_checkpoint


@pytest.mark.parametrize("overrides, pattern", [
    (["queries.mode=bogus"], r"queries.mode: expected one of \('random', 'targets', 'states'\)"),
    (["queries.n=0"], r"queries.n: expected a positive integer"),
    (["queries.start=[0.3,0.3]"], r"queries.start/queries.goal are set but queries.mode=random"),
    (["queries.mode=targets", "queries.start=[0.3,0.3]"], r"queries.goal: required"),
    (["queries.mode=targets", "queries.start=[0.3,0.3,0.1]", "queries.goal=[0.3,0.3]"],
     r"queries.start: expected 2 numbers \(a task-space target of skill arm3_min_norm, m=2\)"),
    (["queries.mode=targets", "queries.start=[[0.3,0.3],[0.4,0.4]]", "queries.goal=[0.3,0.3]"],
     r"queries.goal: expected as many entries as queries.start \(2\), got 1"),
    (["queries.mode=states", "queries.start=[0.1,0.2]", "queries.goal=[0.1,0.2,0.3]"],
     r"queries.start: expected 3 numbers \(a joint state of robot arm3, D=3\)"),
    (["queries.mode=states", "queries.start=[0.1,0.2,0.3]", "queries.goal=[[0.1,0.2,90.0]]"],
     r"queries.goal\[0\]: joint3 = 90 is outside the joint limits"),
    (["geodesic.init=spline"], r"geodesic.init: expected one of"),
    (["+geodesic.steps=3"], r"geodesic.steps: unknown key; expected keys of geodesic: init, "),
    (["num_points=1"], r"num_points: expected an integer >= 2"),
    (["duration=-1"], r"duration: expected a positive number"),
])
def test_bad_settings_fail_before_anything_runs(tmp_path, overrides, pattern):
    # checkpoint=null: a bad setting must not start the training either
    _expect_error(tmp_path, _plan_cfg(tmp_path, None, *overrides), pattern)
    assert not any(tmp_path.iterdir())


def test_unreachable_target_is_named(arm3_checkpoint, tmp_path):
    cfg = _plan_cfg(tmp_path, arm3_checkpoint, "queries.mode=targets",
                    "queries.start=[[0.3,0.3],[0.4,0.4]]", "queries.goal=[[0.5,0.5],[1.5,1.5]]",
                    "logger=none")
    _expect_error(tmp_path, cfg, r"queries.goal\[1\] = \[1.5, 1.5\]: the oracle of skill "
                                 r"arm3_min_norm cannot reach this target")


# ------------------------------------------------------------------ the script
@pytest.mark.integration
def test_plan_script(arm3_checkpoint, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MPLBACKEND": "Agg"}
    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, str(REPO / "plan.py"), f"checkpoint={arm3_checkpoint}", "queries.n=2",
         "num_points=8", "logger=none", f"hydra.run.dir={run_dir}"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    a, s = _load(run_dir)
    assert a["path"].shape == (2, 8, 3) and s["queries"] == 2
    assert (run_dir / "paths.png").is_file() and (run_dir / "plan.log").is_file()
    assert "converged" in (run_dir / "plan.log").read_text()


def test_plan_script_config_error_exits_2(tmp_path, monkeypatch, capsys):
    """plan.py turns a PipelineConfigError raised by the run into one line and exit code 2."""
    from .test_cli import _main

    err = _main("plan", ["queries.mode=targets", "queries.start=[0.3,0.3]",
                         f"hydra.run.dir={tmp_path / 'run'}"], monkeypatch, capsys)
    assert err.startswith("plan.py: queries.goal: required")


# ------------------------------------------------------------------ figure
def _random_model(dim, d, n=40, k=6):
    gen = torch.Generator().manual_seed(0)
    states = torch.randn(n, dim, generator=gen, dtype=torch.float64)
    theta = torch.randn(dim, d, k, generator=gen, dtype=torch.float64)
    return tm.TangentSpaceModel(states[:k].clone(), 1.0, d, states, theta=theta,
                                mean_edge_length=0.5)


@pytest.mark.parametrize("dim, d, kinds", [(3, 2, ("3d", "rectilinear")), (5, 2, ("3d", "3d")),
                                           (2, 1, ("rectilinear", "rectilinear"))])
def test_geodesic_figure(tmp_path, dim, d, kinds):
    model = _random_model(dim, d)
    res = tm.geodesic(model, model.anchors[:3], model.anchors[3:6], num_points=6, max_iter=3)
    m = 3 if kinds[1] == "3d" else 2
    task = res.path[..., :m].sin()
    fig = geodesic_figure(model, res, task, task_anchors=model.anchors[:, :m].sin(),
                          show_initial=True)
    assert tuple(ax.name for ax in fig.axes) == kinds
    if dim > 3:
        assert "PC1" in fig.axes[0].get_xlabel()
    fig.savefig(tmp_path / "f.png")
    # the planned paths are drawn (the initial ones thinner), in joint space for D <= 3
    for ax, drawn_from in zip(fig.axes, (res.path, task)):
        ndim = 3 if ax.name == "3d" else 2
        paths = [_points(ln) for ln in ax.get_lines() if ln.get_linewidth() == 1.6]
        assert len(paths) == 3 and all(p.shape == (6, ndim) for p in paths)
        if drawn_from is task or dim <= 3:
            np.testing.assert_allclose(np.stack(paths), drawn_from[..., :ndim].numpy(),
                                       atol=1e-12)
    initial = [ln for ln in fig.axes[0].get_lines() if ln.get_linewidth() == 0.7]
    assert len(initial) == 3
    one = geodesic_figure(model, res.path)                # paths only: one panel
    assert len(one.axes) == 1
    with pytest.raises(ValueError, match="result"):
        geodesic_figure(model, res.path[..., :1])
    with pytest.raises(ValueError, match="task_paths"):
        geodesic_figure(model, res, task[:1])


# ------------------------------------------------------------------ obstacles
@pytest.mark.parametrize("mode", ["points", "fk"])
def test_obstacle_from_config_is_cleared(arm3_checkpoint, tmp_path, mode):
    start, goal = [[0.2, 0.3]], [[0.5, 0.6]]
    base = ["queries.mode=targets", f"queries.start={start}", f"queries.goal={goal}",
            "logger=none", "duration=null"]
    run(_plan_cfg(tmp_path / "free", arm3_checkpoint, *base, "figure=false"))
    free, _ = _load(tmp_path / "free")
    centre = free["task_path"][0, 10].tolist()          # on the unconstrained path
    radius = 0.05
    out = tmp_path / mode
    summary = run(_plan_cfg(out, arm3_checkpoint, *base, f"obstacle_mode={mode}",
                            f"obstacles=[{{type: sphere, center: {centre}, radius: {radius}}}]"))
    a, s = _load(out)
    assert s["obstacles"] == 1 and s["obstacle_mode"] == mode and summary["clear"] == 1
    dist = lambda p: np.linalg.norm(p - np.array(centre), axis=-1)  # noqa: E731
    assert dist(a["task_unconstrained"][0]).min() < radius           # it was blocked
    assert dist(a["task_path"][0]).min() >= radius                   # and now goes round
    np.testing.assert_array_equal(a["path"][:, 0], a["start"])
    np.testing.assert_array_equal(a["path"][:, -1], a["goal"])
    assert bool(a["clear"].all()) and png_drawn(out / "paths.png")


def test_obstacle_of_the_wrong_task_dimension_is_named(arm3_checkpoint, tmp_path):
    cfg = _plan_cfg(tmp_path, arm3_checkpoint, "logger=none",
                    "obstacles=[{type: sphere, center: [0.3, 0.4, 0.1], radius: 0.05}]")
    with pytest.raises(PipelineConfigError, match=r"obstacles\[0\]\.center"):
        run(cfg)
