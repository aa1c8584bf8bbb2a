"""ALS over shares of the edges (manifold/shard.py): one share is today's fit bit for bit; shares
combined by an injected reduction (threads here, no processes) give the one-process Θ; and two
DDP processes under Lightning give it too, the same on both ranks."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import torch

from torchmanifold.manifold import FitSettings, fit_manifold, prepare_fit
from torchmanifold.manifold import newton
from torchmanifold.manifold import objective as obj
from torchmanifold.manifold.shard import EdgeShard, shard_bounds, shard_problem
from torchmanifold.manifold.solvers import als

from .ddp_als_script import SETTINGS, saddle

REPO = Path(__file__).resolve().parents[2]


def prepared(n=150, **kw):
    settings = FitSettings(**{**SETTINGS, **kw})
    return prepare_fit(saddle(n), settings), settings


class ThreadSum:
    """A reduction among ``world`` threads: each posts its partial sum, all wait, and every one
    returns the sum in rank order (so the same bits on every share, like an all-reduce)."""

    def __init__(self, world: int):
        self.world = world
        self.slots: list = [None] * world
        self.barrier = threading.Barrier(world)
        self.calls = 0

    def shard(self, rank: int) -> EdgeShard:
        def reduce(t):
            self.slots[rank] = t
            self.barrier.wait()
            out = self.slots[0].clone()
            for part in self.slots[1:]:
                out = out + part
            if rank == 0:
                self.calls += 1
            self.barrier.wait()            # nobody posts the next sum before all have read
            return out
        return EdgeShard(reduce=reduce, lead=rank == 0, rank=rank, world=self.world)


def run_shares(problem, theta0, settings, world):
    """als.iterate on ``world`` shares in threads: [(Θ, history)] per share, and the reduction."""
    summed = ThreadSum(world)
    out: list = [None] * world
    errors: list = []

    def work(rank):
        try:
            out[rank] = als.iterate(shard_problem(problem, summed.shard(rank)), theta0, settings)
        except BaseException as err:  # noqa: BLE001 - re-raised in the test's thread
            errors.append(err)
            summed.barrier.abort()

    threads = [threading.Thread(target=work, args=(r,)) for r in range(world)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return out, summed


def test_one_share_is_the_unsharded_fit_bit_for_bit():
    problem, settings = prepared()
    whole = als.iterate(problem.objective, problem.theta0, problem.settings)
    one = EdgeShard(reduce=lambda t: t)
    part = als.iterate(shard_problem(problem.objective, one), problem.theta0, problem.settings)
    assert torch.equal(whole[0], part[0])
    assert whole[1].objective == part[1].objective and whole[1].iterations == part[1].iterations


@pytest.mark.parametrize("world", [2, 3])
def test_shares_summed_by_an_injected_reduction_equal_one_process(world):
    problem, _ = prepared()
    theta, history = als.iterate(problem.objective, problem.theta0, problem.settings)
    results, summed = run_shares(problem.objective, problem.theta0, problem.settings, world)
    assert summed.calls > 0
    for theta_r, history_r in results:
        # every share holds the same Θ and took the same decisions (restarts, stopping)
        assert torch.equal(theta_r, results[0][0])
        assert history_r.objective == results[0][1].objective
        assert history_r.iterations == history.iterations and history_r.best == history.best
        assert history_r.converged == history.converged
        # and it is the one-process Θ up to the rounding of the sums' order: the kept restart
        # to 1e-8; every restart to 1e-8 of its size (the damped Newton steps amplify the
        # rounding ~3× per iteration, most in the restarts dropped early, far from a minimum)
        best = history.best
        torch.testing.assert_close(theta_r[best], theta[best], rtol=0, atol=1e-8)
        size = theta.flatten(1).abs().amax(1)
        assert ((theta_r - theta).flatten(1).abs().amax(1) <= 1e-8 * size).all()
        torch.testing.assert_close(torch.tensor(history_r.objective),
                                   torch.tensor(history.objective), rtol=1e-10, atol=0)
        assert history_r.error == pytest.approx(history.error, rel=1e-10)


def test_sharded_steps_equal_the_whole_steps():
    # each closed-form step on two shares equals the step on all edges
    problem, _ = prepared()
    whole = problem.objective
    theta = problem.theta0
    eps, _ = obj.e_step(theta, whole.features, whole.deltas, 1e-3)
    (lo, mid), (_, hi) = shard_bounds(whole.num_edges, 2)
    step_whole = obj.theta_step(whole, eps, 1e-3)
    newton_whole = newton.newton_step(theta, eps, whole, 1e-3, torch.full((3,), 1e-3))
    summed = ThreadSum(2)
    out: list = [None, None]

    def work(rank, part):
        p = shard_problem(whole, summed.shard(rank))
        out[rank] = (obj.theta_step(p, eps[:, part], 1e-3),
                     newton.newton_step(theta, eps[:, part], p, 1e-3, torch.full((3,), 1e-3)))

    threads = [threading.Thread(target=work, args=(r, s))
               for r, s in enumerate([slice(lo, mid), slice(mid, hi)])]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for step, newton_part in out:
        torch.testing.assert_close(step, step_whole, rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(newton_part, newton_whole, rtol=1e-9, atol=1e-9)


def test_shard_bounds_cover_the_edges_and_reject_empty_shares():
    assert shard_bounds(10, 3) == [(0, 3), (3, 6), (6, 10)]
    assert shard_bounds(4, 1) == [(0, 4)]
    with pytest.raises(ValueError, match="num_edges"):
        shard_bounds(2, 3)
    with pytest.raises(ValueError, match="world"):
        shard_bounds(4, 0)
    problem, _ = prepared()
    part = shard_problem(problem.objective, EdgeShard(reduce=lambda t: t, rank=1, world=2))
    with pytest.raises(ValueError, match="already sharded"):
        shard_problem(part, EdgeShard(reduce=lambda t: t))


@pytest.mark.xdist_group("ddp")   # one DDP run at a time: each starts 2 processes
@pytest.mark.integration
def test_two_process_ddp_als_equals_one_process(tmp_path):
    out = tmp_path / "als.json"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    script = Path(__file__).with_name("ddp_als_script.py")
    proc = subprocess.run([sys.executable, str(script), str(out)], timeout=300, env=env,
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranks = [json.loads(out.read_text()), json.loads((tmp_path / "als.json.rank1").read_text())]
    model = fit_manifold(saddle(150), **SETTINGS)
    fit = model.meta["fit"]
    theta = model.theta.detach().flatten()
    for r in ranks:
        assert r["reductions"] > 0                       # the edges really were sharded
        assert r["theta"] == ranks[0]["theta"] and r["objective"] == ranks[0]["objective"]
        assert r["iterations"] == fit["iterations"] and r["best"] == fit["best"]
        assert r["converged"] == fit["converged"]
        torch.testing.assert_close(torch.tensor(r["theta"], dtype=torch.float64), theta,
                                   rtol=0, atol=1e-8)
