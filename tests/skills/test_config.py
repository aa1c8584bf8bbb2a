"""Skills from configs (torchmanifold.skills.config): the paper's skills, one YAML file each
(package data), give the same costs, tasks, targets and datasets as their hand-written Python
forms did; the robot YAML files agree with the package's robots; each bad key is a clear error
before any oracle work."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import torchmanifold as tm
from torchmanifold.robots import load_robot, rpy
from torchmanifold.robots.registry import robot_config, robot_from_config
from torchmanifold.skills.config import (build_cost, build_targets, cost_terms, reachable_fraction,
                                         skill_from_config)
from torchmanifold.skills.cache import CacheMismatchError
from torchmanifold.skills.registry import SKILL_DIR, skill_config

from ._reference import min_norm_grid, tray_costs, upper_disc_sampler, workspace_sampler

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"
PLANAR4 = REPO / "examples" / "planar4.urdf"     # a robot the package does not ship


# ------------------------------------------------------------------ the Python builders as they
# were before the paper's skills became configs (the reference the configs must reproduce)
def _old_arm3_min_norm():
    robot = load_robot("arm3")
    return tm.Skill(robot, cost=lambda q: q.pow(2).sum(-1), pool=min_norm_grid(),
                    task=lambda q: robot.position(q)[:, :2], name="arm3_min_norm", version="1")


def _old_arm3_weighted():
    robot = load_robot("arm3")
    w = torch.tensor((4.0, 2.0, 1.0), dtype=torch.float64)
    return tm.Skill(robot, cost=lambda q: (q * w.to(q)).pow(2).sum(-1), sampler=upper_disc_sampler,
                    task=lambda q: robot.position(q)[:, :2], name="arm3_weighted", version="1")


def _old_kuka_tray():
    robot = load_robot("kuka")
    j1, j2 = tray_costs(robot)
    return tm.Skill(robot, cost=lambda q: j1(q) + j2(q), sampler=workspace_sampler,
                    name="kuka_tray", version="3", oracle=tm.OracleSettings(starts=16),
                    initial=torch.zeros(1, robot.dof, dtype=torch.float64))


OLD = {"arm3_min_norm": _old_arm3_min_norm, "arm3_weighted": _old_arm3_weighted,
       "kuka_tray": _old_kuka_tray}
SPECS = sorted(OLD)


def _yaml(group: str, name: str) -> dict:
    root = SKILL_DIR.parent if group == "skill" else CONFIGS
    return OmegaConf.to_container(OmegaConf.load(root / group / f"{name}.yaml"), resolve=True)


def test_each_shipped_skill_is_one_yaml_file():
    """The package's skill YAMLs are the only definition: no copy in the repository's configs/,
    no Python module per skill, and load_skill reads exactly those files."""
    assert not (CONFIGS / "skill").exists()
    names = sorted(p.stem for p in SKILL_DIR.glob("*.yaml"))
    assert names == sorted(tm.available_skills() + ["lasa", "pick_place"])
    for old in ("arm3", "kuka"):
        assert not (REPO / "torchmanifold" / "skills" / f"{old}.py").exists()
    for name in SPECS:
        assert skill_config(name) == _yaml("skill", name)
        assert tm.load_skill(name).spec == {**_yaml("skill", name), "type": "config"}


def test_kuka_tray_cost_terms_are_table1s_j1_and_j2():
    skill = tm.load_skill("kuka_tray")
    q = torch.rand(16, 7, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    for new, old in zip(cost_terms(skill.spec["cost"], skill.robot), tray_costs(skill.robot)):
        torch.testing.assert_close(new(q), old(q), rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", ["arm3", "kuka", "nao"])
def test_robot_yaml_files_are_the_package_configs(name):
    assert _yaml("robot", name) == robot_config(name)
    built = robot_from_config(_yaml("robot", name))
    assert built.fingerprint() == load_robot(name).fingerprint() and built.name == name


@pytest.mark.parametrize("name", SPECS)
def test_config_skill_equals_the_python_builder(name):
    new, old = tm.load_skill(name), OLD[name]()
    yaml_built = skill_from_config(_yaml("skill", name), load_robot(old.robot.name))
    gen = torch.Generator().manual_seed(1)
    lo, hi = old.robot.lower, old.robot.upper
    q = lo + (hi - lo) * torch.rand(64, old.dim, generator=gen, dtype=torch.float64)
    for skill in (new, yaml_built):
        assert (skill.name, skill.version, skill.task_dim) == (old.name, old.version, old.task_dim)
        assert skill.oracle == old.oracle
        torch.testing.assert_close(skill.cost(q), old.cost(q), rtol=0, atol=1e-12)
        torch.testing.assert_close(skill.task(q), old.task(q), rtol=0, atol=1e-12)
        # gradients and Hessians too: the oracle's SQP uses both
        for v in q[:4]:
            h_new = torch.autograd.functional.hessian(lambda u: skill.cost(u[None])[0], v)
            h_old = torch.autograd.functional.hessian(lambda u: old.cost(u[None])[0], v)
            torch.testing.assert_close(h_new, h_old, rtol=0, atol=1e-12)
        if old.pool is not None:
            assert torch.equal(skill.pool, old.pool)
        else:
            for seed in (0, 3):
                for n in (1, 7, 100):
                    a = skill.sample(n, torch.Generator().manual_seed(seed))
                    b = old.sample(n, torch.Generator().manual_seed(seed))
                    assert torch.equal(a, b), (seed, n)
        if old.initial is not None:
            assert torch.equal(skill.initial, old.initial)


@pytest.mark.parametrize("name, n", [("arm3_weighted", 12), ("kuka_tray", 3)])
def test_config_skill_data_equal_the_python_builder(name, n):
    new, old = tm.load_skill(name), OLD[name]()
    # the dataset cache's key (robot, cost, task and sampler fingerprinted by evaluation, oracle,
    # chunking) is the same, so both builders read and write the same data files ...
    assert new._key("random", 2, new.chunk_size) == old._key("random", 2, old.chunk_size)
    # ... and the oracle gives both the same optima for the same targets and starts
    x = new.sample(n, torch.Generator().manual_seed(2))
    a = new.solve(x, generator=torch.Generator().manual_seed(2), warn_ties=False)
    b = old.solve(x, generator=torch.Generator().manual_seed(2), warn_ties=False)
    assert torch.equal(a.ok, b.ok) and bool(a.ok.all())
    for f in ("q", "cost"):
        torch.testing.assert_close(getattr(a, f), getattr(b, f), rtol=0, atol=1e-12)


def test_pool_skill_solutions_equal_the_python_builder():
    new, old = tm.load_skill("arm3_min_norm"), _old_arm3_min_norm()
    x = new.pool[::40]
    a = new.solve(x, generator=torch.Generator().manual_seed(0))
    b = old.solve(x, generator=torch.Generator().manual_seed(0))
    assert torch.equal(a.ok, b.ok)
    torch.testing.assert_close(a.q, b.q, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ schema semantics
def _planar4_skill(tmp_path, **over):
    robot = robot_from_config({"name": "planar4", "urdf": str(PLANAR4), "root": "base",
                               "tip": "tip"})
    spec = {"name": "reach4", "robot": "planar4", "task": {"type": "position", "axes": ["x", "y"]},
            "cost": {"type": "joint_quadratic", "weights": [1, 1, 1, 1],
                     "centre": [0.3, 0.5, 0.5, 0.3]},
            "targets": {"type": "box", "low": [0.2, 0.25], "high": [0.5, 0.6]}}
    spec.update(over)
    return robot, spec


def test_joint_quadratic_with_centre_and_a_weighted_sum(tmp_path):
    robot, spec = _planar4_skill(tmp_path)
    q = torch.rand(10, 4, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    c = torch.tensor([0.3, 0.5, 0.5, 0.3], dtype=torch.float64)
    w = torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=torch.float64)
    skill = skill_from_config(spec, robot)
    torch.testing.assert_close(skill.cost(q), (q - c).pow(2).sum(-1))
    torch.testing.assert_close(skill.task(q), robot.position(q)[:, :2])
    cost = build_cost({"type": "sum", "weight": 2.0, "terms": [
        {"type": "joint_quadratic", "weights": w.tolist(), "centre": c.tolist(), "weight": 0.5},
        {"type": "tip_orientation", "angles": ["yaw"], "target": [0.2], "weight": 3.0}]}, robot)
    yaw = rpy(robot.fk(q)[:, :3, :3])[:, 2]
    torch.testing.assert_close(cost(q), 2 * (0.5 * (w * (q - c) ** 2).sum(-1)
                                             + 3 * (yaw - 0.2) ** 2))
    # a planar arm's tip yaw is the sum of its angles
    torch.testing.assert_close(yaw, torch.atan2(torch.sin(q.sum(-1)), torch.cos(q.sum(-1))))


def test_target_types_sample_where_they_say(tmp_path):
    gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    box, _ = build_targets({"type": "box", "low": [0, 1, 2], "high": [1, 2, 4],
                            "centre": [0, 1, 2], "min_distance": 0.5}, 3)
    x = box(500, gen())
    assert x.shape == (500, 3)
    lo, hi = torch.tensor([0.0, 1, 2]), torch.tensor([1.0, 2, 4])
    assert bool(((x >= lo) & (x <= hi)).all())
    assert float((x - lo).norm(dim=1).min()) >= 0.5
    ring, _ = build_targets({"type": "annulus", "centre": [0.1, 0.0], "inner": 0.3, "outer": 0.6,
                             "angles": [0.0, math.pi]}, 2)
    x = ring(2000, gen())
    r = (x - torch.tensor([0.1, 0.0], dtype=torch.float64)).norm(dim=1)
    assert float(r.min()) >= 0.3 - 1e-12 and float(r.max()) <= 0.6 + 1e-12
    assert float(x[:, 1].min()) >= -1e-12
    # uniform by area: the share inside radius rho is (rho² − 0.3²) / (0.6² − 0.3²)
    assert abs(float((r < 0.45).double().mean()) - (0.45 ** 2 - 0.09) / 0.27) < 0.03
    disc, _ = build_targets({"type": "disc", "radius": 0.5}, 2)
    assert float(disc(300, gen()).norm(dim=1).max()) <= 0.5
    _, grid = build_targets({"type": "grid", "low": [0.1, 0.1], "high": [0.6, 0.7],
                             "num": [21, 31]}, 2)
    assert torch.equal(grid, min_norm_grid())
    pts = np.array([[0.3, 0.3], [0.4, 0.35]])
    np.save(tmp_path / "t.npy", pts)
    (tmp_path / "t.csv").write_text("# x, y\n0.3, 0.3\n0.4, 0.35\n")
    for f in ("t.npy", "t.csv"):
        _, pool = build_targets({"type": "file", "path": f}, 2, base_dirs=[tmp_path])
        assert torch.equal(pool, torch.tensor(pts))


def test_file_targets_make_a_pool_skill(tmp_path):
    robot, spec = _planar4_skill(tmp_path)
    np.save(tmp_path / "targets.npy", np.array([[0.3, 0.3], [0.4, 0.35], [0.45, 0.5]]))
    skill = skill_from_config({**spec, "targets": {"type": "file", "path": "targets.npy"}},
                              robot, base_dirs=[tmp_path])
    assert skill.pool.shape == (3, 2)
    data = skill.dataset(n=2, seed=0, cache_dir=False, progress=False)
    torch.testing.assert_close(skill.task(data.q), data.x, atol=1e-6, rtol=0)


def test_config_skills_that_differ_do_not_share_cached_data(tmp_path):
    """Two configs of the same name and version that differ only in the cost's centre: the
    second's dataset is never the first's cached optima — the cache says the cost differs, and
    in another cache dir it holds its own optima."""
    robot, spec = _planar4_skill(tmp_path)
    other = {**spec, "cost": {**spec["cost"], "centre": [-0.3, 0.2, 0.9, 0.1]}}
    a = skill_from_config(spec, robot).dataset(n=4, seed=0, cache_dir=tmp_path, progress=False)
    skill_b = skill_from_config(other, robot)
    with pytest.raises(CacheMismatchError, match="cost"):
        skill_b.dataset(n=4, seed=0, cache_dir=tmp_path, progress=False)
    b = skill_b.dataset(n=4, seed=0, cache_dir=tmp_path / "other", progress=False)
    assert float((a.q - b.q).abs().max()) > 1e-2
    torch.testing.assert_close(b.cost, skill_b.cost(b.q))


def test_reachable_fraction(tmp_path):
    robot, spec = _planar4_skill(tmp_path)
    assert reachable_fraction(skill_from_config(spec, robot), count=8)[0] == 1.0
    far = skill_from_config({**spec, "targets": {"type": "box", "low": [2.0, 2.0],
                                                 "high": [3.0, 3.0]}}, robot)
    assert reachable_fraction(far, count=8) == (0.0, 8)


@pytest.mark.parametrize("change, pattern", [
    ({"cost": {"type": "joint_quadratic", "weights": [1, 1, 1]}},
     r"skill.cost.weights: expected 4 numbers \(one per joint of robot planar4, D=4\), got 3"),
    ({"cost": {"type": "joint_quadratic", "centre": [0, 0, 0, 0, 0]}},
     r"skill.cost.centre: expected 4 numbers"),
    ({"cost": {"type": "sum", "terms": [{"type": "joint_quadratic", "weights": [1, 1]}]}},
     r"skill.cost.terms\[0\].weights: expected 4 numbers"),
    ({"cost": {"type": "min_jerk"}}, r"skill.cost.type: unknown type 'min_jerk'; expected one of "
                                     r"joint_quadratic, tip_orientation, sum"),
    ({"cost": {"type": "joint_quadratic", "wieghts": [1, 1, 1, 1]}},
     r"skill.cost.wieghts: unknown key"),
    ({"task": {"type": "orientation"}}, r"skill.task.type: unknown type 'orientation'"),
    ({"task": {"type": "position", "axes": ["x", "w"]}}, r"skill.task.axes: expected"),
    ({"targets": {"type": "cloud"}}, r"skill.targets.type: unknown type 'cloud'"),
    ({"targets": {"type": "box", "low": [0.5, 0.25], "high": [0.5, 0.6]}},
     r"skill.targets: empty or degenerate box: low\[0\] = 0.5 >= high\[0\] = 0.5"),
    ({"targets": {"type": "box", "low": [0.6, 0.25], "high": [0.5, 0.6]}},
     r"skill.targets: empty or degenerate box"),
    ({"targets": {"type": "box", "low": [0.2, 0.25, 0.0], "high": [0.5, 0.6, 1.0]}},
     r"skill.targets.low: expected 2 numbers \(a point of the m=2 task space\), got 3"),
    ({"targets": {"type": "annulus", "inner": 0.5, "outer": 0.4}}, r"skill.targets: empty annulus"),
    ({"targets": {"type": "file", "path": "nope.npy"}},
     r"skill.targets.path: target file 'nope.npy' does not exist"),
    ({"robot": "kuka"}, r"skill.robot: skill reach4 belongs to robot 'kuka', but the robot "
                        r"given is 'planar4'"),
    ({"type": "lua"}, r"skill.type: unknown type 'lua'"),
    ({"colour": "red"}, r"skill.colour: unknown key"),
])
def test_bad_skill_configs_name_the_key(tmp_path, change, pattern):
    robot, spec = _planar4_skill(tmp_path)
    spec.update(change)
    with pytest.raises(ValueError, match=pattern):
        skill_from_config(spec, robot, base_dirs=[tmp_path])


def test_bad_robot_configs_name_the_key(tmp_path):
    urdf = str(PLANAR4)
    good = {"name": "planar4", "urdf": urdf, "root": "base", "tip": "tip"}
    for change, pattern in [
        ({"urdf": str(tmp_path / "missing.urdf")}, r"robot.urdf: URDF file .*missing.urdf' does "
                                                   r"not exist"),
        ({"urdf": "package://not_a_package_here/x.urdf"}, r"robot.urdf: .*not installed"),
        ({"root": "world"}, r"robot.root: 'world' is not a link of the URDF"),
        ({"tip": "hand"}, r"robot.tip: 'hand' is not a link of the URDF"),
        ({"joints": ["j1", "j9"]}, r"robot.joints: 'j9' is not a movable joint"),
        ({"fixed": {"j4": 9.0}, "joints": ["j1", "j2", "j3"]}, r"robot.fixed: 'j4' = 9.0 is "
                                                               r"outside its limits"),
        ({"tip": None}, r"robot.tip: required"),
        ({"links": 3}, r"robot.links: unknown key"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            robot_from_config({**good, **change})
    sub = robot_from_config({**good, "joints": ["j1", "j2", "j3"], "fixed": {"j4": 0.2}})
    assert sub.dof == 3 and sub.fixed_joint_positions["j4"] == 0.2


def test_python_skill_configs_name_their_factory(tmp_path, monkeypatch):
    for name in ("nao_balance", "nao_walk_left", "nao_walk_right"):
        spec = _yaml("skill", name)
        assert spec["type"] == "python" and spec["robot"] == "nao"
        assert spec["factory"] == f"torchmanifold.skills.nao:{name}"
    arm3 = load_robot("arm3")
    (tmp_path / "my_skills.py").write_text(
        "import torch\nimport torchmanifold as tm\n\n"
        "def weighted_reach(robot):\n"
        "    return tm.Skill(robot, cost=lambda q: q.pow(2).sum(-1), pool=torch.zeros(1, 2),\n"
        "                    task=lambda q: robot.position(q)[:, :2], name='weighted_reach')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = {"name": "mine", "robot": "arm3", "type": "python",
            "factory": "my_skills:weighted_reach"}
    skill = skill_from_config(spec, arm3)          # a factory (robot) -> Skill
    assert skill.name == "weighted_reach" and skill.robot is arm3
    with pytest.raises(ValueError, match=r"skill.factory: required for type python"):
        skill_from_config({"name": "arm3_weighted", "robot": "arm3", "type": "python"}, arm3)
    spec = {"name": "mine", "robot": "arm3", "type": "python",
            "factory": "torchmanifold.skills.config:arm3_weighted_factory_missing"}
    with pytest.raises(ValueError, match=r"skill.factory: cannot import"):
        skill_from_config(spec, arm3)


def test_schema_documents_every_key():
    """Each key of the skill and robot schemas has a type, a default and a meaning (the table
    the docs render), and the shipped YAMLs use only keys the schema has."""
    from torchmanifold.pipeline.schema import RobotConfig
    from torchmanifold.skills.schema import SkillConfig, schema_table

    for schema in (SkillConfig, RobotConfig):
        rows = schema_table(schema)
        assert rows and all(len(r) == 4 and r[1] and r[2] for r in rows)
        undocumented = [r[0] for r in rows if not r[3]]
        assert not undocumented, undocumented
    keys = {r[0] for r in schema_table(SkillConfig)}
    assert {"cost.terms.weights", "targets.min_distance", "model_defaults.d"} <= keys
