import pytest
import torch

import torchmanifold as tm
from ._reference import upper_disc_sampler


def test_grid_pool_and_subsample(arm3_data):
    skill, grid, data = arm3_data
    assert len(grid) == 651 and grid.meta["success_rate"] == 1.0
    assert data.q.shape == (100, 3) and data.x.shape == (100, 2)
    assert torch.equal(data.traj, torch.arange(100))
    assert float((skill.task(data.q) - data.x).norm(dim=1).max()) <= 1e-6
    assert torch.allclose(skill.cost(data.q), data.cost)
    again = skill.dataset(100, seed=0, progress=False)
    assert torch.equal(again.q, data.q)
    other = skill.dataset(100, seed=1, progress=False)
    assert not torch.equal(other.x, data.x)


def _small_skill(version="1"):
    robot = tm.load_robot("arm3")
    return tm.Skill(robot, cost=lambda q: q.pow(2).sum(-1), sampler=upper_disc_sampler,
                    task=lambda q: robot.position(q)[:, :2], name="test_reach", version=version,
                    oracle=tm.OracleSettings(starts=4))


def test_random_dataset_is_cached_and_a_changed_definition_is_refused(tmp_path):
    skill = _small_skill()
    data = skill.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    files = [f for f in tmp_path.iterdir() if f.suffix != ".lock"]     # and the stream's lock
    assert [f.name for f in files] == ["test_reach_random_seed0.pt"]
    assert len(data) == 12 and float((skill.task(data.q) - data.x).norm(dim=1).max()) <= 1e-6
    torch.testing.assert_close(data.cost, skill.cost(data.q))
    mtime = files[0].stat().st_mtime_ns
    assert torch.equal(skill.dataset(12, seed=0, cache_dir=tmp_path, progress=False).q, data.q)
    assert files[0].stat().st_mtime_ns == mtime            # read, not rewritten
    stale = _small_skill(version="2")                      # the definition changed
    with pytest.raises(tm.skills.cache.CacheMismatchError, match="different skill"):
        stale.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    assert files[0].stat().st_mtime_ns == mtime            # not overwritten either
    assert not list(tmp_path.glob(".*.tmp"))


def test_user_skill_on_user_robot_feeds_fit(tmp_path):
    skill = _small_skill()
    data = skill.dataset(40, seed=0, cache_dir=False, progress=False)
    model = tm.fit_manifold(data, d=2, num_kernels=6)
    assert model.dim == 3 and model.d == 2


def test_skill_errors():
    with pytest.raises(ValueError, match="unknown skill 'nope'.*arm3_min_norm"):
        tm.load_skill("nope")
    robot = tm.load_robot("arm3")
    with pytest.raises(ValueError, match="cost"):
        tm.Skill(robot, cost=3, sampler=upper_disc_sampler)
    with pytest.raises(ValueError, match="sampler"):
        tm.Skill(robot, cost=lambda q: q.sum(-1))
    with pytest.raises(ValueError, match="n: expected"):
        _small_skill().dataset(0)
    with pytest.raises(ValueError, match=r"\(B, 3\)"):
        _small_skill().cost(torch.zeros(2, 4, dtype=torch.float64))
    with pytest.raises(ValueError, match="pool"):
        tm.load_skill("arm3_min_norm").dataset(1000, progress=False)


def test_unreachable_sampler_is_reported(tmp_path):
    robot = tm.load_robot("arm3")
    far = tm.Skill(robot, cost=lambda q: q.pow(2).sum(-1),
                   sampler=lambda n, g: torch.full((n, 2), 5.0, dtype=torch.float64),
                   task=lambda q: robot.position(q)[:, :2], name="far",
                   oracle=tm.OracleSettings(starts=2, max_iter=10))
    with pytest.raises(ValueError, match="unreachable"):
        far.dataset(2, cache_dir=False, progress=False)
