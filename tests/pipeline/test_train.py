"""The training entry point: config composition, robot -> skill defaulting, clear errors, and a
small end-to-end run of ``run(cfg)`` (checkpoint, TensorBoard events, figure, summary)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.errors import HydraException

import torchmanifold as tm
from torchmanifold.pipeline import (PipelineConfigError, format_summary, resolve_skill, run,
                                    tangent_figure)
from torchmanifold.pipeline.config import resolve
from torchmanifold.pipeline.heldout import split_edges

from .conftest import compose_config, png_drawn

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"




def _compose(overrides=(), output_dir=None):
    return compose_config("train", overrides, output_dir=output_dir)


# ------------------------------------------------------------------ composition
def test_default_config_is_arm3_min_norm():
    cfg = _compose()
    assert cfg.robot.name == "arm3" and cfg.robot.skill == "arm3_min_norm"
    assert cfg.get("skill") is None                  # the robot's default, read when resolved
    res = resolve(cfg, check_reach=False)
    assert res.skill.name == "arm3_min_norm" and res.skill_config["robot"] == "arm3"
    assert res.robot_config["urdf_sha256"] == tm.load_robot("arm3").urdf_sha256
    assert Path(res.robot_config["urdf_path"]).is_absolute()
    assert cfg.model.d == 2 and cfg.model.num_kernels == 10 and cfg.model.lam == 1e-3
    assert cfg.model.restarts == 3 and cfg.model.solver == "als" and cfg.model.max_iter == 300
    assert cfg.data.n == 100 and cfg.data.seed == 0
    assert cfg.trainer.accelerator == "cpu" and cfg.trainer.devices == 1
    assert cfg.trainer.max_epochs == cfg.model.max_iter
    assert "tensorboard" in cfg.logger


def test_robot_picks_its_default_skill():
    cfg = _compose(["robot=kuka", "model.d=4", "model.num_kernels=20"])
    assert cfg.robot.name == "kuka" and resolve_skill(cfg).name == "kuka_tray"
    assert cfg.model.d == 4 and cfg.model.num_kernels == 20


def test_skill_override_and_auto_dimension():
    cfg = _compose(["robot=arm3", "skill=arm3_weighted", "model.d=auto"])
    assert cfg.skill.name == "arm3_weighted" and cfg.model.d == "auto"
    assert resolve_skill(cfg).name == "arm3_weighted"


def test_experiment_kuka():
    cfg = _compose(["experiment=kuka"])
    assert cfg.robot.name == "kuka" and resolve_skill(cfg).name == "kuka_tray"
    assert cfg.model.d == 4 and cfg.model.num_kernels == 20


def test_ddp_trainer_and_no_logger():
    cfg = _compose(["trainer=ddp", "logger=none"])
    assert cfg.trainer.devices == 2 and cfg.trainer.strategy == "ddp"
    assert not any(cfg.logger.values()) and not cfg.logger.tensorboard


# ------------------------------------------------------------------ errors
def test_mismatched_robot_and_skill():
    cfg = _compose(["robot=kuka", "skill=arm3_weighted"])
    pattern = r"skill=arm3_weighted is a skill of robot 'arm3'.*robot=kuka"
    with pytest.raises(PipelineConfigError, match=pattern):
        resolve_skill(cfg)


def test_nao_skills_resolve():
    cfg = _compose(["robot=nao"])
    assert resolve_skill(cfg).name == "nao_balance"          # the robot's default skill
    assert (cfg.model.d, cfg.model.num_kernels) == (4, 20)
    assert resolve_skill(_compose(["robot=nao", "skill=nao_walk_left"])).name == "nao_walk_left"
    assert resolve_skill(_compose(["robot=nao", "skill=nao_walk_right"])).swing == "r_sole"
    with pytest.raises(PipelineConfigError, match=r"skill=nao_balance is a skill of robot 'nao'"):
        resolve_skill(_compose(["robot=kuka", "skill=nao_balance"]))


def test_demonstration_skills_need_no_robot():
    for overrides, name, dim, k in ((["skill=pick_place"], "pick_place", 3, 5),
                                    (["skill=lasa", "skill.shape=Snake"], "lasa:Snake", 2, 20),
                                    (["robot=nao", "skill=lasa"], "lasa:Angle", 2, 20)):
        cfg = _compose(overrides)
        res = resolve(cfg)
        assert res.kind == "demonstrations" and res.robot is None and res.robot_config is None
        assert res.skill.name == name and res.skill.dim == dim and res.per_demo == 100
        assert (cfg.model.d, cfg.model.num_kernels) == (1, k)       # the LfD set-up
        with pytest.raises(PipelineConfigError, match=rf"skill={name} is a set of demonstrations"):
            resolve_skill(cfg)
    with pytest.raises(PipelineConfigError, match=r"skill.shape: unknown LASA shape 'Circle'"):
        resolve(_compose(["skill=lasa", "skill.shape=Circle"]))


def test_unknown_skill_names():
    with pytest.raises(HydraException, match=r"skill/nonexistent"):
        _compose(["skill=nonexistent"])
    cfg = _compose(["robot.skill=nonexistent"])
    with pytest.raises(PipelineConfigError, match=r"robot.skill: robot arm3's default skill "
                                                  r"'nonexistent' has no config "
                                                  r"skill/nonexistent.yaml.*arm3_min_norm"):
        resolve_skill(cfg)


def test_bad_model_settings_fail_before_the_oracle(tmp_path):
    for override, pattern in [("model.d=3", r"model.d: .*1 <= d < D = 3"),
                              ("model.num_kernels=500",
                               r"model.num_kernels=500 with data.n=100: 500 kernels need at least "
                               r"as many points, got 100"),
                              ("model.solver=lbfgs", r"model.solver"),
                              ("model.d=two", r"model.d")]:
        cfg = _compose([override], output_dir=tmp_path)
        with pytest.raises(PipelineConfigError, match=pattern):
            run(cfg)
    assert not any(tmp_path.iterdir())       # nothing written


# ------------------------------------------------------------------ held-out split
def test_split_edges_is_a_seeded_partition():
    edges = torch.stack([torch.arange(50), torch.arange(1, 51)], 1)
    graph = tm.manifold.NeighbourGraph(edges=edges, num_points=51, mode="knn", size=1,
                                       mean_length=1.0)
    train, held = split_edges(graph, 0.2, seed=3)
    assert len(held) == 10 and len(train.edges) == 40
    both = torch.cat([train.edges, held]).tolist()
    assert sorted(map(tuple, both)) == sorted(map(tuple, edges.tolist()))
    assert torch.equal(split_edges(graph, 0.2, seed=3)[1], held)
    with pytest.raises(ValueError, match="heldout_fraction"):
        split_edges(graph, 1.0, seed=0)


# ------------------------------------------------------------------ end to end
@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = _compose(["data.n=60", "model.max_iter=30", "data.progress=false", "callbacks=none"],
                   output_dir=out)
    return out, run(cfg)


def test_run_writes_a_loadable_checkpoint(small_run):
    out, summary = small_run
    path = out / "checkpoints" / "model.pt"
    assert Path(summary["checkpoint"]) == path and path.is_file()
    model = tm.TangentSpaceModel.load(path)
    assert model.dim == 3 and model.d == 2 and model.num_kernels == 10
    assert model.anchors.shape == (60, 3)
    assert model.meta["skill"] == "arm3_min_norm" and model.meta["robot"] == "arm3"
    assert model.meta["heldout"]["kind"] == "pool"
    assert not list(path.parent.glob(".*tmp"))          # no half-written files left
    basis = model(model.anchors[:5])
    assert basis.shape == (5, 3, 2) and torch.isfinite(basis).all()


def test_run_fits_what_fit_manifold_fits(small_run):
    """One fitting path: the pipeline (Trainer, loggers, the config's LightningModule) and
    tm.fit_manifold on the same data and settings give the same Θ to 1e-12."""
    out, summary = small_run
    model = tm.TangentSpaceModel.load(out / "checkpoints" / "model.pt")
    data = tm.load_skill("arm3_min_norm").dataset(60, seed=0, progress=False)
    ref = tm.fit_manifold(data, d=2, num_kernels=10, seed=0, lam=1e-3, restarts=3, max_iter=30,
                          tol=1e-3, neighbours=6)
    assert ref.meta["fit"]["iterations"] == summary["iterations"] > 1
    assert ref.meta["fit"]["best"] == summary["best_restart"]
    assert ref.meta["fit"]["converged"] == summary["converged"]
    torch.testing.assert_close(model.centres, ref.centres, rtol=0, atol=0)
    torch.testing.assert_close(model.theta, ref.theta, rtol=0, atol=1e-12)
    torch.testing.assert_close(torch.tensor(model.meta["fit"]["objective"]),
                               torch.tensor(ref.meta["fit"]["objective"]), rtol=1e-12, atol=0)
    assert model.mean_edge_length == ref.mean_edge_length
    assert model.meta["settings"] == ref.meta["settings"]


def test_run_summary_is_sane(small_run):
    _, s = small_run
    assert (s["robot"], s["skill"], s["points"], s["D"], s["d"], s["K"]) == \
        ("arm3", "arm3_min_norm", 60, 3, 2, 10)
    assert 1 <= s["iterations"] <= 30
    assert math.isfinite(s["final_error"]) and 0 <= s["final_error"] < 0.1
    assert math.isfinite(s["heldout_error"]) and 0 <= s["heldout_error"] < 0.1
    # the pool minus the 60 training points, linked by their own graph
    assert s["heldout"]["kind"] == "pool" and s["heldout"]["pairs"] > 0
    assert s["heldout"]["points"] == 651 - 60
    assert s["graph"]["edges"] == s["train_edges"] > 0


def test_run_writes_tensorboard_events_and_figure(small_run):
    out, s = small_run
    events = list((out / "tensorboard").glob("events.out.tfevents*"))
    assert events
    assert png_drawn(Path(s["figure"]))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = acc.Tags()
    for tag in ("train/objective_restart0", "train/objective_restart2", "train/objective_best",
                "train/error", "eval/heldout_error"):
        assert tag in tags["scalars"], tag
    assert len(acc.Scalars("train/objective_best")) == s["iterations"]
    assert "tangent_field" in tags["images"]
    assert abs(acc.Scalars("eval/heldout_error")[-1].value - s["heldout_error"]) < 1e-6
    # the states at a joint limit: counted on the training states, in the summary and TensorBoard
    model = tm.TangentSpaceModel.load(s["checkpoint"])
    q, lo, hi = model.anchors.double(), model.lower.double(), model.upper.double()
    at = ((q - lo).abs() <= 1e-6) | ((hi - q).abs() <= 1e-6)
    assert s["at_limit"] == int(at.any(1).sum())
    assert acc.Scalars("eval/states_at_limit")[-1].value == s["at_limit"]
    assert f"{s['at_limit']} of {s['points']} states at a limit" in format_summary(s)


def test_demonstration_skill_trains_as_the_lfd_experiments_fit(tmp_path):
    """skill=pick_place: 100 points per demonstration, the temporal radius graph, d = 1, K = 5:
    the model tm.fit_manifold fits with that set-up (experiments/_lfd.py), and a held-out error
    on the demonstrations between the training points."""
    cfg = _compose(["skill=pick_place", "model.max_iter=40", "logger=none", "callbacks=none"],
                   output_dir=tmp_path)
    summary = run(cfg)
    skill = tm.load_skill("pick_place")
    assert (summary["robot"], summary["skill"], summary["points"], summary["d"], summary["K"]) == \
        (None, "pick_place", 500, 1, 5)
    assert summary["heldout"]["kind"] == "between" and summary["heldout"]["points"] == 5 * 99
    assert 0 <= summary["heldout_error"] < 0.05
    assert summary["at_limit"] is None                      # no robot, no limits
    model = tm.TangentSpaceModel.load(summary["checkpoint"])
    assert model.meta["robot_config"] is None
    assert model.meta["skill_config"]["source"] == "pick_place"
    data = skill.dataset(per_demo=100)
    ref = tm.fit_manifold(data, d=1, num_kernels=5, seed=0, lam=1e-3, restarts=3, max_iter=40,
                          tol=1e-3, radius=1e-6 * skill.extent)
    assert ref.meta["graph"]["edges"] == summary["graph"]["edges"]
    torch.testing.assert_close(model.theta, ref.theta, rtol=1e-6, atol=1e-9)


# ------------------------------------------------------------------ figure
def _random_model(dim, d, n=40, k=6):
    gen = torch.Generator().manual_seed(0)
    states = torch.randn(n, dim, generator=gen, dtype=torch.float64)
    theta = torch.randn(dim, d, k, generator=gen, dtype=torch.float64)
    return tm.TangentSpaceModel(states[:k].clone(), 1.0, d, states, theta=theta), states


@pytest.mark.parametrize("dim, d, kind", [(2, 1, "rectilinear"), (3, 2, "3d")])
def test_tangent_figure_low_dimensions(tmp_path, dim, d, kind):
    model, states = _random_model(dim, d)
    fig = tangent_figure(model, states, context=states[:5] + 0.1, length=0.5)
    ax = fig.axes[0]
    assert ax.name == kind and ax.get_xlabel() == "q1"
    fig.savefig(tmp_path / "f.png")
    # one arrow set per tangent direction, an arrow at each of the 40 states
    from matplotlib.quiver import Quiver

    arrows = [c for c in ax.collections if isinstance(c, Quiver) or "Line3D" in type(c).__name__]
    assert len(arrows) == d
    if dim == 2:                    # 2-D: at the states, along the orthonormal tangent, length 0.5
        basis = model.orthonormal_basis(states).detach().numpy()          # (N, 2, 1)
        (q,) = arrows
        np.testing.assert_allclose(np.column_stack([q.X, q.Y]), states.numpy(), atol=1e-12)
        np.testing.assert_allclose(np.column_stack([q.U, q.V]), 0.5 * basis[:, :, 0],
                                   atol=1e-12)
    else:                           # 3-D: shaft and two head strokes per arrow
        assert all(len(a.get_segments()) == 3 * 40 for a in arrows)


def test_tangent_figure_for_d_gt_3_uses_principal_components():
    model, states = _random_model(5, 2)
    fig = tangent_figure(model, states, max_points=20)
    ax = fig.axes[0]
    assert ax.name == "3d" and "PC1" in ax.get_xlabel()
    with pytest.raises(ValueError, match="states"):
        tangent_figure(model, states[:, :3])


@pytest.mark.integration
@pytest.mark.parametrize("skill", ["nao_walk_left", "nao_balance"])
def test_nao_training_runs(tmp_path, skill):
    # 40 poses (4 oracle steps, or ~100 balance targets): about half a minute of oracle time
    cfg = _compose(["robot=nao", f"skill={skill}", "data.n=40", "model.num_kernels=10",
                    "data.progress=false", f"data.cache_dir={tmp_path / 'data'}", "callbacks=none",
                    "logger=none"], output_dir=tmp_path)
    summary = run(cfg)
    model = tm.TangentSpaceModel.load(summary["checkpoint"])
    assert model.dim == 11 and model.d == 4 and summary["points"] == 40


def test_summary_names_the_face_pieces():
    from torchmanifold.pipeline.train import _named_piece

    pieces = [{"piece": "interior", "states": 250, "fit": {}},
              {"piece": "face 0", "sides": [0, 0, 0, 1], "joints": {"q3": 1}, "states": 50,
               "fit": {}}]
    named = [_named_piece(p, ["a", "b", "c", "elbow"]) for p in pieces]
    assert named[1] == {"piece": "face 0", "states": 50, "joints": {"elbow": 1}}
    s = {"skill": "s", "robot": "r", "points": 300, "D": 4, "d": 2, "K": 10,
         "graph": {"mode": "knn", "size": 6, "edges": 900}, "train_edges": 800,
         "heldout": {"description": "pool"}, "iterations": 5, "converged": True,
         "best_restart": 0, "objective": 1.0, "final_error": 1e-3, "heldout_error": 2e-3,
         "at_limit": 50, "at_limit_joints": {"elbow": 50}, "pieces": named,
         "data_seconds": 1.0, "fit_seconds": 1.0, "checkpoint": "m.pt"}
    text = format_summary(s)
    assert "50 of 300 states at a limit (elbow: 50; a piece of the field for each of 1 face(s): " \
           "elbow at upper (50 states))" in text
    s["pieces"] = []
    assert "the learnt field is one-sided there" in format_summary(s)
