"""The per-edge small linear algebra and the structured products of the fitting objective."""
import pytest
import torch

from torchmanifold.manifold import edgewise
from torchmanifold.manifold import newton
from torchmanifold.manifold import objective as obj


def spd_batch(lead, d, e, seed=0, dtype=torch.float64):
    """(lead..., d, d, E) SPD matrices and the same as (lead..., E, d, d) for torch.linalg."""
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(*lead, e, d, d + 2, generator=g, dtype=dtype)
    m = a @ a.transpose(-1, -2) + 1e-3 * torch.eye(d, dtype=dtype)
    return m.movedim(-3, -1).contiguous(), m


@pytest.mark.parametrize("d", [1, 2, 4, 6])
def test_cholesky_and_solves_match_torch(d):
    m_t, m = spd_batch((3,), d, 50)
    chol = edgewise.cholesky(m_t)
    ref = torch.linalg.cholesky(m)                                        # (3, E, d, d)
    assert torch.allclose(chol.movedim(-1, -3), ref, rtol=1e-10, atol=1e-12)
    b = torch.randn(3, d, 50, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    b_ref = b.movedim(-1, -2)[..., None]                                  # (3, E, d, 1)
    y = edgewise.solve_lower(chol, b)
    assert torch.allclose(y.movedim(-1, -2), torch.linalg.solve_triangular(ref, b_ref, upper=False)[..., 0],
                          rtol=1e-9, atol=1e-11)
    x = edgewise.solve_lower(chol, b, transpose=True)
    assert torch.allclose(x.movedim(-1, -2),
                          torch.linalg.solve_triangular(ref.transpose(-1, -2), b_ref, upper=True)[..., 0],
                          rtol=1e-9, atol=1e-11)
    sol = edgewise.spd_solve(m_t, b)
    assert torch.allclose(sol.movedim(-1, -2), torch.linalg.solve(m, b_ref)[..., 0], rtol=1e-8, atol=1e-10)


def test_solves_broadcast_over_leading_dimensions():
    m_t, _ = spd_batch((2,), 3, 20)
    chol = edgewise.cholesky(m_t)
    rhs = torch.randn(2, 5, 3, 20, dtype=torch.float64)                   # 5 right-hand sides each
    many = edgewise.solve_lower(chol[:, None], rhs)
    one_by_one = torch.stack([edgewise.solve_lower(chol, rhs[:, i]) for i in range(5)], 1)
    assert torch.allclose(many, one_by_one, rtol=0, atol=0)


@pytest.mark.parametrize("k", [5, 30])       # moments of f_ek f_el / rows ε ⊗ f formed
def test_kron_gram_equals_explicit_rows(k):
    g = torch.Generator().manual_seed(0)
    feats = torch.rand(40, k, generator=g, dtype=torch.float64)
    problem = obj.TangentProblem(deltas=torch.randn(40, 3, generator=g, dtype=torch.float64),
                                 features=feats, smooth=torch.eye(k, dtype=torch.float64),
                                 scale=1.0)
    eps = torch.randn(2, 40, 3, generator=g, dtype=torch.float64)
    rows = (eps[..., :, None] * feats[None, :, None, :]).reshape(2, 40, 3 * k)  # g_e = ε_e ⊗ f_e
    assert torch.allclose(obj.kron_gram(eps, problem), rows.transpose(1, 2) @ rows, rtol=1e-12)
    rhs = obj._eps_times_deltas(eps, problem)
    assert torch.allclose(rhs, rows.transpose(1, 2) @ problem.deltas, rtol=1e-12)


@pytest.mark.parametrize("m_rows", [3, 30])
def test_long_matmul_is_a_matmul(m_rows):
    b = torch.randn(m_rows, 200, dtype=torch.float64)
    m = torch.randn(200, 10, dtype=torch.float64)
    assert torch.allclose(obj.long_matmul(b, m), b @ m, rtol=1e-12, atol=1e-12)


def test_tangents_layouts_agree():
    theta = torch.randn(2, 4, 3, 6, dtype=torch.float64)
    feats = torch.rand(25, 6, dtype=torch.float64)
    assert torch.allclose(obj.tangents_t(theta, feats).permute(0, 3, 1, 2),
                          obj.tangents(theta, feats), rtol=1e-12, atol=1e-14)


def test_newton_step_and_gram_do_not_depend_on_the_edge_blocks(monkeypatch):
    """Summing over blocks of edges (to keep temporaries in cache) changes nothing."""
    from torchmanifold.manifold.fit import init_features, prepare_graph

    g = torch.Generator().manual_seed(0)
    x = torch.sin(torch.rand(80, 2, generator=g, dtype=torch.float64)
                  @ torch.randn(2, 4, generator=g, dtype=torch.float64))
    states, graph = prepare_graph(x)
    centres, sigma = init_features(states, 5, 0)
    problem = obj.build_problem(states, graph.edges, centres, sigma)
    theta = obj.random_theta(3, 4, 2, 5, dtype=torch.float64, device="cpu", generator=g)
    eps, _ = obj.e_step(theta, problem.features, problem.deltas, 1e-3)
    damping = torch.full((3,), 1e-3, dtype=torch.float64)
    def products():   # kron_gram by moments (d = 2, R = 3) and by rows (d = 1, R = 1)
        return (newton.newton_step(theta, eps, problem, 1e-3, damping), obj.kron_gram(eps, problem),
                obj.kron_gram(eps[:1, :, :1].contiguous(), problem))
    whole = products()
    monkeypatch.setattr(obj, "EDGE_BLOCK", 7)
    assert len(obj.edge_blocks(problem.num_edges)) > 10
    blocked = products()
    for a, b in zip(whole, blocked):
        assert torch.allclose(a, b, rtol=1e-10, atol=1e-12)
