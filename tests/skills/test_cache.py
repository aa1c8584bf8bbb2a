"""The dataset cache (torchmanifold.skills.cache) and the chunked generation (skills.generate):
keys that see every change, resumable bit-identical streams, one progress bar, shipped data."""
import importlib.util
import os
from pathlib import Path

import pytest
import torch

import torchmanifold as tm
from torchmanifold.skills import cache as cache_mod
from torchmanifold.skills.cache import (CacheError, CacheMismatchError, StreamFiles, digest,
                                        key_diff, shipped_data_dir)
from torchmanifold.skills.skill import limit_meta

from torchmanifold.skills.registry import skill_config
from torchmanifold.skills.targets import build_targets

from ._reference import planar_tip

# arm3_weighted's targets (the upper half disc; the same draws as the hand-written
# _reference.upper_disc_sampler, tests/skills/test_config.py): a sampler Ray's workers unpickle
upper_disc_sampler, _ = build_targets(skill_config("arm3_weighted")["targets"], 2)

REPO = Path(__file__).resolve().parents[2]
FAST = tm.OracleSettings(starts=3, neighbour_starts=2, max_iter=60)


def reach(cost=None, sampler=upper_disc_sampler, name="custom", chunk_size=16, **kw):
    """A small user skill on arm3 (D = 3, m = 2) with fast oracle settings."""
    robot = tm.load_robot("arm3")
    return tm.Skill(robot, cost=cost or (lambda q: q.pow(2).sum(-1)), sampler=sampler,
                    task=planar_tip(robot), name=name, oracle=kw.pop("oracle", FAST),
                    chunk_size=chunk_size, **kw)


def same(a: torch.Tensor, b: torch.Tensor) -> None:
    """Bit for bit, NaN (the states of failed targets) equal to NaN."""
    torch.testing.assert_close(a, b, rtol=0, atol=0, equal_nan=True)


def same_optima(rows: dict, shipped: dict) -> None:
    """Regenerated rows against shipped ones made by the full search before the adaptive one:
    the same targets and flags (every other column, exactly), the same optima to solver
    tolerance on the solved rows (``cost*`` columns within 1e-6 · (1 + |J|), ``q*`` states
    within 1e-6); the audit's columns are new."""
    ok = rows["ok"]
    same(ok, shipped["ok"])
    for k, ref in shipped.items():
        got = rows[k]
        if k.startswith(("cost", "q")):
            keep = ok.view(-1, *([1] * (got.dim() - 1))).expand_as(got)
            if k.startswith("cost"):
                assert bool(((got - ref).abs() <= 1e-6 * (1 + ref.abs()))[keep].all()), k
            else:
                torch.testing.assert_close(got[keep], ref[keep], rtol=0, atol=1e-6)
        elif k != "ok":
            same(got, ref)


def weighted(q):
    return (q * torch.tensor([4.0, 2.0, 1.0], dtype=q.dtype)).pow(2).sum(-1)


# ------------------------------------------------------------------ defect 1 of issue 14
def test_two_costs_on_one_robot_never_share_data(tmp_path):
    """Two skills on the same robot that differ only in their cost: the second one's dataset
    is never the first one's optima — a loud error, or (refresh / another name) its own data."""
    first, second = reach(), reach(cost=weighted)
    a = first.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    assert torch.allclose(a.cost, first.cost(a.q))
    with pytest.raises(CacheMismatchError, match=r"different cost.*refresh=True") as err:
        second.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    assert err.value.parts == ["cost"]
    assert torch.equal(first.dataset(12, seed=0, cache_dir=tmp_path, progress=False).q, a.q)
    # another name: a file of its own, the second cost's optima
    other = reach(cost=weighted, name="custom_weighted")
    b = other.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    torch.testing.assert_close(b.cost, weighted(b.q))
    assert torch.equal(b.x, a.x)                     # same sampler, same seed: same targets
    assert float((b.q - a.q).abs().max()) > 0.1      # but other optima
    # the second cost's optima are cheaper under it than the first one's, target by target
    assert bool((weighted(b.q) <= weighted(a.q) + 1e-9).all())
    # refresh: regenerated in place under the second cost
    c = second.dataset(12, seed=0, cache_dir=tmp_path, progress=False, refresh=True)
    torch.testing.assert_close(c.cost, weighted(c.q))
    assert torch.equal(c.q, b.q)
    with pytest.raises(CacheMismatchError, match="cost"):
        first.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    stored = sorted(p.name for p in tmp_path.iterdir() if p.suffix != ".lock")  # + each's lock
    assert stored == ["custom_random_seed0.pt", "custom_weighted_random_seed0.pt"]


def test_the_key_names_each_part_that_changes():
    base = reach()
    k = base._key("random", 0, 16)
    robot = tm.load_robot("arm3")
    assert key_diff(k, reach()._key("random", 0, 16)) == []
    # the same cost written differently (other summation order) has the same fingerprint
    assert key_diff(k, reach(cost=lambda q: q[:, 2] ** 2 + q[:, 1] ** 2 + q[:, 0] ** 2)
                    ._key("random", 0, 16)) == []
    assert key_diff(k, reach(cost=weighted)._key("random", 0, 16)) == ["cost"]
    assert key_diff(k, reach(oracle=tm.OracleSettings(starts=5))._key("random", 0, 16)) == \
        ["oracle"]
    moved = reach(sampler=lambda n, g: upper_disc_sampler(n, g) * 0.9)
    assert key_diff(k, moved._key("random", 0, 16)) == ["targets"]
    xy = tm.Skill(robot, cost=lambda q: q.pow(2).sum(-1), sampler=upper_disc_sampler,
                  task=lambda q: robot.position(q)[:, [1, 0]], oracle=FAST, chunk_size=16)
    assert key_diff(k, xy._key("random", 0, 16)) == ["task"]
    assert key_diff(k, reach(initial=torch.zeros(1, 3, dtype=torch.float64))
                    ._key("random", 0, 16)) == ["initial"]
    assert key_diff(k, reach(version="2")._key("random", 0, 16)) == ["skill"]
    assert key_diff(k, base._key("random", 1, 32)) == ["seed", "chunk"]
    other_robot = dict(k, robot={**k["robot"], "upper": [1.0, 1.0, 1.0]})
    assert key_diff(k, other_robot) == ["robot"]
    err = CacheMismatchError(Path("f.pt"), ["robot"], cache_mod._detail(k, other_robot, ["robot"]))
    assert "robot: upper" in str(err) and isinstance(err, ValueError)


def test_digest_rounds_noise_and_sees_changes():
    x = torch.linspace(-2.0, 3.0, 50, dtype=torch.float64)
    assert digest(x) == digest(x + 1e-14) == digest(x.clone())
    assert digest(x) != digest(x + 1e-6)
    assert digest(x) != digest(x[:-1])
    assert digest(x.reshape(5, 10)) != digest(x.reshape(10, 5))
    assert digest(None) != digest(torch.zeros(1))


# ------------------------------------------------------------------ resumable streams
def test_interrupted_generation_resumes_bit_identical(tmp_path, monkeypatch):
    skill = reach()
    saved = []
    real_save = StreamFiles.save_part

    def interrupt_after_two(self, c, rows):
        real_save(self, c, rows)
        saved.append(c)
        if len(saved) == 2:
            raise KeyboardInterrupt                   # Ctrl-C right after the 2nd chunk

    monkeypatch.setattr(StreamFiles, "save_part", interrupt_after_two)
    with pytest.raises(KeyboardInterrupt):
        skill.dataset(50, seed=3, cache_dir=tmp_path / "a", progress=False)
    monkeypatch.setattr(StreamFiles, "save_part", real_save)
    parts = tmp_path / "a" / "custom_random_seed3.parts"
    assert sorted(p.name for p in parts.iterdir()) == ["chunk_00000.pt", "chunk_00001.pt"]
    assert not (tmp_path / "a" / "custom_random_seed3.pt").exists()
    # the re-run computes only the missing chunks
    computed = []
    real_rows = tm.Skill.chunk_rows
    monkeypatch.setattr(tm.Skill, "chunk_rows",
                        lambda self, kind, seed, c: computed.append(c) or real_rows(self, kind,
                                                                                    seed, c))
    resumed = skill.dataset(50, seed=3, cache_dir=tmp_path / "a", progress=False)
    assert computed[0] == 2 and len(computed) >= 2              # 50 points need >= 4 chunks
    whole = reach().dataset(50, seed=3, cache_dir=tmp_path / "b", progress=False)
    for f in ("q", "x", "cost", "traj"):
        assert torch.equal(getattr(resumed, f), getattr(whole, f)), f
    assert resumed.meta == whole.meta
    stream_a = torch.load(tmp_path / "a" / "custom_random_seed3.pt", weights_only=True)["rows"]
    stream_b = torch.load(tmp_path / "b" / "custom_random_seed3.pt", weights_only=True)["rows"]
    for k in stream_b:                                          # failed targets included
        same(stream_a[k], stream_b[k])
    assert not parts.exists()                                   # parts cleaned up when done
    assert not list((tmp_path / "a").glob(".*.tmp"))
    # uncached generation runs the same stream
    assert torch.equal(reach().dataset(50, seed=3, cache_dir=False, progress=False).q, whole.q)


def test_parallel_workers_give_bit_identical_data(tmp_path):
    one = reach().dataset(40, seed=2, cache_dir=False, progress=False)
    two = reach().dataset(40, seed=2, cache_dir=tmp_path, progress=False, workers=2)
    for f in ("q", "x", "cost"):
        assert torch.equal(getattr(one, f), getattr(two, f)), f
    assert not (tmp_path / "custom_random_seed2.parts").exists()
    with pytest.raises(ValueError, match="workers"):
        reach().dataset(4, cache_dir=False, progress=False, workers=0)


def test_a_larger_n_extends_the_same_stream(tmp_path):
    skill = reach()
    small = skill.dataset(10, seed=0, cache_dir=tmp_path, progress=False)
    large = skill.dataset(40, seed=0, cache_dir=tmp_path, progress=False)
    assert torch.equal(large.q[:10], small.q) and torch.equal(large.x[:10], small.x)
    blob = torch.load(tmp_path / "custom_random_seed0.pt", weights_only=True)
    assert blob["chunks"] == len(blob["rows"]["ok"]) // 16 and int(blob["rows"]["ok"].sum()) >= 40
    mtime = (tmp_path / "custom_random_seed0.pt").stat().st_mtime_ns
    assert torch.equal(skill.dataset(25, seed=0, cache_dir=tmp_path, progress=False).q,
                       large.q[:25])
    assert (tmp_path / "custom_random_seed0.pt").stat().st_mtime_ns == mtime   # read only
    assert not torch.equal(skill.dataset(10, seed=1, cache_dir=tmp_path, progress=False).x,
                           small.x)


def test_unreadable_cache_file_is_an_error_until_refreshed(tmp_path):
    skill = reach()
    data = skill.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    path = tmp_path / "custom_random_seed0.pt"
    path.write_bytes(b"corrupt")
    with pytest.raises(CacheError, match=r"cannot be read.*refresh=True"):
        skill.dataset(12, seed=0, cache_dir=tmp_path, progress=False)
    assert path.read_bytes() == b"corrupt"                       # not overwritten
    again = skill.dataset(12, seed=0, cache_dir=tmp_path, progress=False, refresh=True)
    assert torch.equal(again.q, data.q)


def test_one_progress_bar_with_total_and_rejected_count(tmp_path, monkeypatch):
    import tqdm.auto

    bars = []

    class Recorder:
        def __init__(self, total=None, initial=0, **kw):
            self.total, self.n, self.postfix = total, initial, ""
            bars.append(self)

        def set_postfix_str(self, s, refresh=True):
            self.postfix = s

        def refresh(self):
            pass

        def close(self):
            pass

    monkeypatch.setattr(tqdm.auto, "tqdm", Recorder)
    half_far = reach(sampler=lambda n, g: torch.cat([upper_disc_sampler(n - n // 2, g),
                                                     torch.full((n // 2, 2), 5.0,
                                                                dtype=torch.float64)]))
    data = half_far.dataset(20, seed=0, cache_dir=tmp_path, progress=True)
    rows = torch.load(tmp_path / "custom_random_seed0.pt", weights_only=True)["rows"]
    assert len(data) == 20 and len(rows["ok"]) == 3 * 16        # 3 chunks of 8 + 8 targets
    assert len(bars) == 1                                        # and one bar
    assert bars[0].total == 20 and bars[0].n == 20
    assert bars[0].postfix == f"rejected {int((~rows['ok']).sum())}"
    assert int((~rows["ok"]).sum()) >= 24                        # the far half, at least


def test_unreachable_targets_report_the_reachable_fraction():
    robot = tm.load_robot("arm3")
    far = tm.Skill(robot, cost=lambda q: q.pow(2).sum(-1),
                   sampler=lambda n, g: torch.full((n, 2), 5.0, dtype=torch.float64),
                   task=planar_tip(robot), name="far", chunk_size=8,
                   oracle=tm.OracleSettings(starts=2, max_iter=10))
    with pytest.raises(ValueError, match=r"solved only 0 of 8 sampled targets \(reachable "
                                         r"fraction 0.0%\)"):
        far.dataset(2, cache_dir=False, progress=False)


# ------------------------------------------------------------------ limits in the data
def test_limit_counts_are_planted_exactly():
    lower = torch.tensor([-1.0, -2.0, 0.0], dtype=torch.float64)
    upper = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    q = torch.tensor([[1.0, 0.0, 1.0],                 # joint a at its upper limit
                      [0.0, -2.0 + 5e-7, 0.0],         # b within 1e-6 of lower, c at lower
                      [1.0 - 2e-6, 0.0, 1.5],          # 2e-6 inside: not at a limit
                      [0.5, 0.5, 0.5]], dtype=torch.float64)
    out = limit_meta(q, lower, upper, ["a", "b", "c"])
    assert out == {"at_limit": 2, "at_limit_joints": {"a": 1, "b": 1, "c": 1}}


def test_datasets_carry_the_robot_limits(arm3_data):
    skill, grid, data = arm3_data
    for d in (grid, data, data.subset(torch.arange(5))):
        assert torch.equal(d.lower, skill.robot.lower.double())
        assert torch.equal(d.upper, skill.robot.upper.double())
        assert d.lower.dtype == torch.float64 and d.lower.shape == (3,)
    expected = limit_meta(data.q, data.lower, data.upper, skill.robot.joint_names)
    assert data.meta["at_limit"] == expected["at_limit"]
    assert data.meta["at_limit_joints"] == expected["at_limit_joints"]
    demo = tm.load_skill("lasa:Angle").dataset(per_demo=10)
    assert demo.lower is None and demo.upper is None


def test_saturating_optimum_is_counted():
    """A cost that pushes the base joint beyond its limit (π): the optima sit at the limit (the
    arm reaches back over its base), and the data say so."""
    robot = tm.load_robot("arm3")
    upper = float(robot.upper[0])
    box = torch.tensor([[-0.1, 0.1], [0.1, 0.2]], dtype=torch.float64)   # within reach from π
    push = tm.Skill(robot, cost=lambda q: (q[:, 0] - 4.0).pow(2) + q[:, 1:].pow(2).sum(-1),
                    sampler=lambda n, g: box[:, 0] + (box[:, 1] - box[:, 0]) * torch.rand(
                        n, 2, generator=g, dtype=torch.float64),
                    task=planar_tip(robot), oracle=FAST, chunk_size=16)
    data = push.dataset(10, seed=0, cache_dir=False, progress=False)
    assert torch.allclose(data.q[:, 0], torch.full((10,), upper, dtype=torch.float64))
    assert data.meta["at_limit"] == 10 and data.meta["at_limit_joints"] == {"joint1": 10}


# ------------------------------------------------------------------ shipped data
SHIPPED_DIR = shipped_data_dir()
SHIPPED = sorted(SHIPPED_DIR.glob("*.pt")) if SHIPPED_DIR else []
needs_shipped = pytest.mark.skipif(SHIPPED_DIR is None, reason="TORCHMANIFOLD_SHIPPED='' turns "
                                                               "the shipped datasets off")


def _skill_of(stem: str):
    """The skill of a shipped file, as data/ship.py makes it."""
    spec = importlib.util.spec_from_file_location("ship", REPO / "data" / "ship.py")
    ship = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship)
    return ship.load(stem.rsplit("_", 2)[0])


@needs_shipped
def test_the_paper_datasets_ship_and_are_recognised():
    names = {p.stem for p in SHIPPED}
    assert {"arm3_min_norm_pool_seed0", "arm3_weighted_random_seed0", "kuka_tray_random_seed0",
            "nao_walk_left_steps_seed0", "nao_walk_right_steps_seed0",
            "nao_balance_random_seed0"} <= names
    assert sum(p.stat().st_size for p in SHIPPED) < 4 * 2 ** 20            # a few MB at most
    for path in SHIPPED:
        blob = torch.load(path, weights_only=True)
        skill = _skill_of(path.stem)
        if "_steps_" in path.stem:
            key = {**skill._steps_key(skill, skill.phase_skill("shift"), blob["key"]["chunk"]),
                   "seed": 0}
        else:
            kind = path.stem.rsplit("_", 2)[1]
            key = skill._key(kind, 0, skill.chunk_size)
        assert key_diff(blob["key"], key) == [], path.name


@needs_shipped
def test_shipped_data_is_read_without_the_oracle_or_a_copy(tmp_path, monkeypatch):
    def no_oracle(*a, **k):
        raise AssertionError("the oracle ran")

    monkeypatch.setattr(tm.Skill, "_solve_rows", no_oracle)
    monkeypatch.setattr(tm.skills.nao.NaoWalk, "step_rows", no_oracle)
    grid = tm.load_skill("arm3_min_norm").pool_dataset(cache_dir=tmp_path, progress=False)
    assert len(grid) == 651 and grid.meta["success_rate"] == 1.0
    kuka = tm.load_skill("kuka_tray").dataset(100, seed=0, cache_dir=tmp_path, progress=False)
    assert kuka.q.shape == (100, 7) and kuka.meta["at_limit"] >= 0
    _, sw, sh = tm.load_skill("nao_walk_left").steps(25, cache_dir=tmp_path)
    assert sw.q.shape == sh.q.shape == (250, 11)
    assert len(tm.load_skill("nao_balance").dataset(500, cache_dir=tmp_path, progress=False)) \
        == 500
    assert list(tmp_path.iterdir()) == []            # read in place, nothing written


@needs_shipped
def test_regenerated_chunks_equal_the_shipped_data():
    """The oracle still makes the shipped data: a few chunks regenerated, the same optima, and
    the audit finds no cheaper state."""
    grid = tm.load_skill("arm3_min_norm")
    blob = torch.load(shipped_data_dir() / "arm3_min_norm_pool_seed0.pt", weights_only=True)
    size = grid.chunk_size
    for c in (0, blob["chunks"] - 1):
        rows = grid.chunk_rows("pool", 0, c)
        same_optima(rows, {k: v[c * size:(c + 1) * size] for k, v in blob["rows"].items()})
        assert int(rows["audited"].sum()) >= min(8, len(rows["ok"]))
        assert not bool(rows["audit_cheaper"].any())
    weighted_skill = tm.load_skill("arm3_weighted")
    blob = torch.load(shipped_data_dir() / "arm3_weighted_random_seed0.pt", weights_only=True)
    rows = weighted_skill.chunk_rows("random", 0, 1)
    same_optima(rows, {k: v[size:2 * size] for k, v in blob["rows"].items()})


def test_tests_do_not_write_into_the_repository():
    data = Path(os.environ["TORCHMANIFOLD_DATA"]).resolve()
    assert REPO not in data.parents and data != REPO / "data"
    assert cache_mod.default_data_dir().resolve() == data


@needs_shipped
@pytest.mark.integration
@pytest.mark.parametrize("stem", ["kuka_tray_random_seed0", "nao_balance_random_seed0",
                                  "nao_walk_left_steps_seed0", "nao_walk_right_steps_seed0"])
def test_first_chunk_of_every_shipped_stream_regenerates(stem):
    """(slow: ~30 s a chunk) chunk 0 of each oracle-heavy shipped stream, regenerated."""
    blob = torch.load(SHIPPED_DIR / f"{stem}.pt", weights_only=True)
    skill = _skill_of(stem)
    rows = skill.step_rows(0, 0) if "_steps_" in stem else skill.chunk_rows("random", 0, 0)
    size = len(rows["ok"])
    same_optima(rows, {k: v[:size] for k, v in blob["rows"].items()})
