"""The oracle's adaptive search and its audit (skills/oracle_search.py): the same optima as the
full multi-start search, within the limits and on the targets; a planted miss that the audit
counts; the counts in the dataset's metadata, through the cache and with a warning."""
from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch
import yaml

import torchmanifold as tm
from torchmanifold.robots.registry import robot_from_config
from torchmanifold.skills import oracle_search
from torchmanifold.skills.config import skill_from_config
from torchmanifold.skills.oracle import solve_batch
from torchmanifold.skills.oracle_search import audit_count

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "my_configs"
LOWER = torch.tensor([-1.0, -1.0], dtype=torch.float64)
UPPER = torch.tensor([1.0, 1.0], dtype=torch.float64)


def arm7_reach():
    """The 7-DoF user case of examples/: arm7.urdf with skill reach7 (a joint-quadratic cost)."""
    robot = robot_from_config(yaml.safe_load((EXAMPLES / "robot" / "arm7.yaml").read_text()),
                              base_dirs=[EXAMPLES / "robot"])
    spec = yaml.safe_load((EXAMPLES / "skill" / "reach7.yaml").read_text())
    return skill_from_config(spec, robot, base_dirs=[EXAMPLES / "skill"])


def two_wells(q):
    """q0² plus, in q1, a broad local well at −0.2 (J ≈ 0) and a narrow global one at 0.9
    (J ≈ −0.29)."""
    return (q[:, 0] ** 2 + (q[:, 1] + 0.2) ** 2
            - 1.5 * torch.exp(-((q[:, 1] - 0.9) / 0.08) ** 2))


def first_coordinate(q):
    return q[:, :1]


def wells(settings, monkeypatch=None, weaken=False):
    if weaken:          # one spread start per target, no continuation, stop at once
        monkeypatch.setattr(oracle_search, "BLOCKS", settings.starts)
        monkeypatch.setattr(oracle_search, "AGREE", 1)
    x = torch.linspace(-0.5, 0.5, 12, dtype=torch.float64)[:, None]
    return solve_batch(x, two_wells, first_coordinate, LOWER, UPPER, settings,
                       generator=torch.Generator().manual_seed(0), search="adaptive", audit=1.0)


def test_the_audit_counts_a_planted_miss(monkeypatch):
    normal = wells(tm.OracleSettings(starts=16))
    assert bool(normal.audited.all()) and not bool(normal.audit_cheaper.any())
    assert bool((normal.q[:, 1] - 0.9).abs().lt(0.05).all())             # the global well
    weak = wells(tm.OracleSettings(starts=16, neighbour_starts=0), monkeypatch, weaken=True)
    # the full search found the narrow well where the weakened one stopped in the broad one,
    # and the audited targets keep the full search's state
    assert int(weak.audit_cheaper.sum()) > 0
    assert torch.allclose(weak.cost, normal.cost, atol=1e-9)


def test_audit_count_and_bad_arguments():
    assert [audit_count(b, 0.05) for b in (0, 3, 64, 300)] == [0, 3, 8, 15]
    assert audit_count(64, 0.0) == 0 and audit_count(64, 1.0) == 64
    x = torch.zeros(2, 1, dtype=torch.float64)
    with pytest.raises(ValueError, match="^search: expected"):
        solve_batch(x, two_wells, first_coordinate, LOWER, UPPER, search="fast")
    with pytest.raises(ValueError, match="^audit: expected"):
        solve_batch(x, two_wells, first_coordinate, LOWER, UPPER, search="adaptive", audit=2.0)


@pytest.mark.parametrize("make", [arm7_reach, lambda: tm.load_skill("kuka_tray")],
                         ids=["arm7_reach7", "kuka_tray"])
def test_adaptive_optima_equal_the_full_search(make):
    skill = make()
    x = skill.sample(24, torch.Generator().manual_seed(4))
    full = skill.solve(x, generator=torch.Generator().manual_seed(1), warn_ties=False)
    fast = skill.solve(x, generator=torch.Generator().manual_seed(1), warn_ties=False,
                       search="adaptive", audit=0.05)
    again = skill.solve(x, generator=torch.Generator().manual_seed(1), warn_ties=False,
                        search="adaptive", audit=0.05)
    for f in ("q", "cost", "audited", "audit_cheaper"):            # deterministic, to the bit
        torch.testing.assert_close(getattr(fast, f), getattr(again, f), rtol=0, atol=0,
                                   equal_nan=True)
    assert torch.equal(fast.ok, full.ok) and int(fast.audited.sum()) == 8
    assert not bool(fast.audit_cheaper.any())
    ok = fast.ok
    assert bool(((fast.cost - full.cost)[ok].abs() <= 1e-6 * (1 + full.cost[ok].abs())).all())
    assert bool(skill.robot.within_limits(fast.q[ok]).all())
    assert float((skill.task(fast.q[ok]) - x[ok]).norm(dim=1).max()) <= 1e-6


def test_audit_counts_reach_the_metadata_through_the_cache(tmp_path, monkeypatch):
    skill = tm.Skill(tm.load_robot("arm3"), cost=lambda q: q.pow(2).sum(-1),
                     sampler=lambda n, g: torch.tensor([[0.5, 0.3]], dtype=torch.float64)
                     + 0.1 * torch.rand(n, 2, generator=g, dtype=torch.float64),
                     task=lambda q: tm.load_robot("arm3").position(q)[:, :2], name="audited",
                     oracle=tm.OracleSettings(starts=4, neighbour_starts=2), chunk_size=16)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # a clean audit: no warning
        data = skill.dataset(32, cache_dir=tmp_path, progress=False)
    assert data.meta["audited"] == 16 and data.meta["audit_cheaper"] == 0   # 8 of each chunk
    real = tm.Skill._solve_rows

    def planted(self, x, generator):                   # the audit found a cheaper state once
        rows = real(self, x, generator)
        rows["audit_cheaper"] = rows["audited"] & (torch.arange(len(x)) == rows["audited"]
                                                   .nonzero()[0, 0])
        return rows
    monkeypatch.setattr(tm.Skill, "_solve_rows", planted)
    with pytest.warns(UserWarning, match=r"audit re-solved 16 .* cheaper state for 2 of them"):
        made = skill.dataset(32, cache_dir=tmp_path, progress=False, refresh=True)
    monkeypatch.setattr(tm.Skill, "_solve_rows", lambda *a: pytest.fail("the oracle ran"))
    with pytest.warns(UserWarning, match="cheaper state for 2"):
        read = skill.dataset(32, cache_dir=tmp_path, progress=False)
    assert made.meta == read.meta and read.meta["audit_cheaper"] == 2


def test_rows_made_before_the_audit_read_as_not_audited():
    from torchmanifold.skills.generate import concat_rows

    old = {"ok": torch.tensor([True, True]), "cost": torch.tensor([1.0, 2.0])}
    new = {"ok": torch.tensor([True]), "cost": torch.tensor([3.0]),
           "audited": torch.tensor([True]), "audit_cheaper": torch.tensor([False])}
    rows = concat_rows([old, new])
    assert rows["audited"].tolist() == [False, False, True]
    assert rows["audit_cheaper"].dtype == torch.bool and rows["cost"].tolist() == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("make", [lambda: arm7_reach().robot, lambda: tm.load_robot("kuka")],
                         ids=["arm7", "kuka"])
def test_closed_form_position_derivatives_equal_autograd(make):
    robot = make()
    g = torch.Generator().manual_seed(2)
    q = robot.lower + torch.rand(3, robot.dof, generator=g, dtype=torch.float64) \
        * (robot.upper - robot.lower)
    p, jac, hess = robot.position_derivatives(q)
    for i in range(len(q)):
        def tip(z):
            return robot.position(z[None])[0]
        assert torch.allclose(p[i], tip(q[i]), atol=1e-14)
        assert torch.allclose(jac[i], torch.autograd.functional.jacobian(tip, q[i]), atol=1e-12)
        for k in range(3):
            ref = torch.autograd.functional.hessian(lambda z, k=k: tip(z)[k], q[i])
            assert torch.allclose(hess[i, k], ref, atol=1e-12)
