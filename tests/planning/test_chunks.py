"""Large batches in chunks (planning/batch.in_chunks): projections, manifold distances and free
geodesics of a batch split into chunks equal those of the whole batch at once."""
import pytest
import torch

import torchmanifold as tm
from torchmanifold.planning import batch


@pytest.fixture(scope="module")
def arm3():
    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(100, seed=0, progress=False)
    return data, tm.fit_manifold(data, d=2, num_kernels=10, seed=0)


def _states(data, n, seed, noise):
    g = torch.Generator().manual_seed(seed)
    q = data.q[torch.randint(0, len(data.q), (n,), generator=g)]
    return q + noise * torch.randn(q.shape, generator=g, dtype=q.dtype)


def test_projection_in_chunks_equals_the_whole_batch(arm3, monkeypatch):
    data, model = arm3
    q = _states(data, 13, 0, 0.1)
    whole = tm.projection(model, q)
    monkeypatch.setattr(batch, "CHUNK_QUERIES", 5)              # chunks of 5, 5 and 3
    parts = tm.projection(model, q)
    for name in ("q", "distance", "start", "path", "support_distance"):
        torch.testing.assert_close(getattr(parts, name), getattr(whole, name), atol=1e-10, rtol=0)
    for name in ("converged", "iterations", "extrapolation", "at_limit"):
        assert torch.equal(getattr(parts, name), getattr(whole, name)), name
    torch.testing.assert_close(tm.manifold_distance(model, q), whole.distance, atol=1e-10, rtol=0)
    start = tm.project(model, q)                                # with given starts
    torch.testing.assert_close(tm.project(model, q, start), start, atol=1e-8, rtol=0)


def test_free_geodesics_in_chunks_equal_the_whole_batch(arm3, monkeypatch):
    data, model = arm3
    start, goal = data.q[:11], data.q[40:51]
    whole = tm.geodesic(model, start, goal)
    monkeypatch.setattr(batch, "CHUNK_QUERIES", 4)
    parts = tm.geodesic(model, start, goal)
    for name in ("path", "length", "manifold_error", "initial"):
        torch.testing.assert_close(getattr(parts, name), getattr(whole, name), atol=1e-10, rtol=0)
    assert torch.equal(parts.converged, whole.converged)
    assert torch.equal(parts.iterations, whole.iterations)
    with pytest.raises(ValueError, match="initial"):             # checked before the chunks
        tm.geodesic(model, start, goal, initial=whole.path[:, ::2])


def test_in_chunks_writes_rows_once_and_keeps_shared_fields():
    from dataclasses import dataclass

    @dataclass
    class Out:
        rows: torch.Tensor
        pair: torch.Tensor
        label: str

    calls = []

    def solve(x, extra):
        calls.append(len(x))
        assert extra is None
        return Out(rows=x * 2, pair=torch.stack([x, -x], 1), label="same")

    x = torch.arange(float(batch.CHUNK_QUERIES * 2 + 3))
    out = batch.in_chunks(solve, len(x), x, None)
    assert calls == [batch.CHUNK_QUERIES, batch.CHUNK_QUERIES, 3]
    assert torch.equal(out.rows, x * 2) and torch.equal(out.pair, torch.stack([x, -x], 1))
    assert out.label == "same"
