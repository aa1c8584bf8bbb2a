"""The learning objective of §III-B and its two alternating closed-form steps (§III-C).

For each neighbour pair (i, j) with midpoint x̄ = (xⁱ + xʲ)/2 and difference Δ = xʲ − xⁱ:

    err(Θ) = min_ε Σ_e ||H_Θ(x̄_e) ε_e − Δ_e||²                         (Eq. 1)
           + λ Σ_e ||ε_e||² + λ Σ_{e,e' share a point} ||H_Θ(x̄_e) − H_Θ(x̄_e')||²_F  (Eq. 2)

H_Θ(x̄) ε = Θ_mat (ε ⊗ f(x̄)) with Θ_mat ∈ R^{D × dK}, so for fixed ε the Θ-step is one linear
least-squares problem whose (dK × dK) normal matrix GᵀG (G = rows ε_e ⊗ f_e) is shared by all D
rows of Θ — the Kronecker rows of Eq. 8–9 are never formed. The paper compresses each point's
neighbourhood by an SVD (Eq. 3); we keep the per-pair form of Eq. 1, which is exact and as cheap.

All functions are batched over R independent restarts: Θ has shape (R, D, d, K).
Inside the solvers the per-edge quantities (H_e, ε_e, their d × d systems) are kept with the edge
index last, so each step is a few GEMMs and whole-array operations (:mod:`.edgewise`) rather than
thousands of tiny batched matrix calls; the public functions keep the (R, E, ...) layout.

A problem may hold only a share of the edges (``problem.shard``, :mod:`.shard`): every sum over
edges is then this share's partial sum followed by ``shard.reduce``, and the terms that are not
sums over edges are added by the lead share only. Without a shard nothing changes (not a bit).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import torch

from . import edgewise
from .rbf import rbf_features
from .shard import EdgeShard


EDGE_BLOCK = 4096
"""Edges per block of the products that sum over edges: their (R, D, d, block) temporaries then
stay in cache (beyond a few thousand edges whole-array passes become memory-bound)."""


def edge_blocks(num_edges: int) -> list[slice]:
    """Consecutive blocks of at most :data:`EDGE_BLOCK` edges covering 0 … E − 1."""
    return [slice(s, min(s + EDGE_BLOCK, num_edges)) for s in range(0, num_edges, EDGE_BLOCK)]


@dataclass(frozen=True)
class TangentProblem:
    """The data of the fitting problem, built once per data set.

    Attributes:
        deltas: (E, D) neighbour differences Δ_e, in units of their RMS length.
        features: (E, K) RBF features at the pair midpoints f(x̄_e).
        smooth: (K, K) PSD matrix S with Σ_{e,e'} ||H(x̄_e) − H(x̄_e')||²_F = Σ_rows θᵀ S θ,
            scaled by E / (number of edge pairs).
        scale: Σ_e ||Δ_e||², for the normalised error.
        shard: None (all edges here), or how this process's share of the edges combines its
            partial sums with the other shares' (:class:`.shard.EdgeShard`); ``deltas`` and
            ``features`` then hold the share's edges, ``smooth`` and ``scale`` are the whole
            problem's.
    """

    deltas: torch.Tensor
    features: torch.Tensor
    smooth: torch.Tensor
    scale: float
    shard: EdgeShard | None = None

    def total(self, partial: torch.Tensor) -> torch.Tensor:
        """A sum over this problem's edges made the sum over all edges (identity unsharded)."""
        return partial if self.shard is None else self.shard.reduce(partial)

    @property
    def lead(self) -> bool:
        """Whether this share adds the terms that are not sums over edges (True unsharded)."""
        return self.shard is None or self.shard.lead

    @property
    def num_edges(self) -> int:
        return self.deltas.shape[0]

    @cached_property
    def deltas_t(self) -> torch.Tensor:
        """(D, E) Δ with the edge index last (:mod:`.edgewise`'s layout)."""
        return self.deltas.T.contiguous()

    @cached_property
    def feature_pairs(self) -> torch.Tensor:
        """(E, K(K+1)/2) products f_ek f_el for k ≤ l (for :func:`kron_gram`), built once."""
        i, j = torch.triu_indices(self.features.shape[1], self.features.shape[1],
                                  device=self.features.device)
        return self.features[:, i] * self.features[:, j]


def smoothness_matrix(features: torch.Tensor, edges: torch.Tensor, num_points: int) -> torch.Tensor:
    """S = Σ over pairs of edges that share a point of (f_e − f_e')(f_e − f_e')ᵀ.

    For the n_i edges at point i, Σ_{e<e'} (f_e − f_e')(f_e − f_e')ᵀ = n_i Σ_e f_e f_eᵀ − s_i s_iᵀ
    with s_i = Σ_e f_e, which avoids enumerating the Σ n_i² pairs.

    Args:
        features: (E, K) edge features.
        edges: (E, 2) point indices of each edge.
        num_points: N.

    Returns:
        (K, K) symmetric PSD matrix.
    """
    e = edges.to(features.device)
    degree = torch.bincount(e.reshape(-1), minlength=num_points).to(features.dtype)
    weight = degree[e[:, 0]] + degree[e[:, 1]]                     # (E,)
    sums = torch.zeros(num_points, features.shape[1], dtype=features.dtype, device=features.device)
    sums.index_add_(0, e[:, 0], features)
    sums.index_add_(0, e[:, 1], features)
    smooth = (features * weight[:, None]).T @ features - sums.T @ sums
    return 0.5 * (smooth + smooth.T)


def build_problem(states: torch.Tensor, edges: torch.Tensor, centres: torch.Tensor,
                  sigma: torch.Tensor) -> TangentProblem:
    """Assemble the fitting problem from states and a neighbourhood graph.

    So that λ means the same for any data scale and graph density, the differences are measured
    in units of their RMS length and the smoothness term is averaged per pair of edges that share
    a point (relative to the number of edges). With raw units λ = 1e-3 would regularise data in
    radians far harder than data in degrees; the tangent spaces do not depend on the unit.

    Args:
        states: (N, D) training states.
        edges: (E, 2) neighbour pairs.
        centres: (K, D) RBF centres.
        sigma: () RBF bandwidth.
    """
    e = edges.to(states.device)
    xi, xj = states[e[:, 0]], states[e[:, 1]]
    deltas = xj - xi
    deltas = deltas / deltas.pow(2).sum(-1).mean().sqrt()
    features = rbf_features(0.5 * (xi + xj), centres, sigma)  # at midpoints: a centred estimate
    degree = torch.bincount(e.reshape(-1), minlength=states.shape[0]).to(states.dtype)
    pairs = float((degree * (degree - 1) / 2).sum().clamp_min(1.0))
    smooth = smoothness_matrix(features, e, states.shape[0]) * (e.shape[0] / pairs)
    return TangentProblem(deltas=deltas, features=features, smooth=smooth,
                          scale=float(deltas.pow(2).sum()))


def tangents(theta: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """H for each restart and edge. theta: (R, D, d, K), features: (E, K) -> (R, E, D, d)."""
    return torch.einsum("rkaj,ej->reka", theta, features)


def tangents_t(theta: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """H with the edge index last (the layout of :mod:`.edgewise`): (R, D, d, E), one GEMM.

    Args:
        theta: (R, D, d, K).
        features: (E, K).
    """
    r, dim, d, k = theta.shape
    return (theta.reshape(r * dim * d, k) @ features.T).view(r, dim, d, -1)


def long_matmul(b: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    """b @ m for b (M, E), m (E, Q) with a long inner dimension E. When M ≥ Q it is computed as
    (mᵀbᵀ)ᵀ, the order BLAS runs faster for those shapes. Returns (M, Q), possibly a transposed
    view."""
    return (m.T @ b.T).T if b.shape[0] >= m.shape[1] else b @ m


def hth_t(h_t: torch.Tensor) -> torch.Tensor:
    """HᵀH (R, d, d, E) from H (R, D, d, E), accumulated row by row of H (no (R, D, d, d, E)
    temporary)."""
    out = h_t[:, 0, :, None, :] * h_t[:, 0, None, :, :]
    for a in range(1, h_t.shape[1]):
        out.addcmul_(h_t[:, a, :, None, :], h_t[:, a, None, :, :])
    return out


def add_diagonal(m: torch.Tensor, value) -> torch.Tensor:
    """m + value·I for m (R, d, d, E) (a new tensor)."""
    out = m.clone()
    idx = torch.arange(m.shape[1], device=m.device)
    out[:, idx, idx, :] += value
    return out


def e_step(theta: torch.Tensor, features: torch.Tensor, deltas: torch.Tensor, lam: float,
           reduce=None):
    """Alignment factors ε_e = (HᵀH + λI)⁻¹ HᵀΔ_e (Eq. 4–6 with the ε regulariser).

    Args:
        theta: (R, D, d, K).
        features: (E, K) features at the pair midpoints.
        deltas: (E, D).
        lam: λ.
        reduce: for a share of the edges, the sum over shares of the (R,) data term
            (:meth:`TangentProblem.total`); None: these are all the edges.

    Returns:
        ((R, E, d) ε, (R,) data term Σ_e ||H_e ε_e − Δ_e||²).
    """
    h_t = tangents_t(theta, features)                                     # (R, D, d, E)
    hth = hth_t(h_t)
    htd = (h_t * deltas.T[None, :, None, :]).sum(1)                       # HᵀΔ: (R, d, E)
    eps = edgewise.spd_solve(add_diagonal(hth, lam), htd)                # (R, d, E)
    # ||Hε − Δ||² = εᵀHᵀHε − 2εᵀHᵀΔ + ||Δ||², reusing the Gram terms
    quad = (eps[:, :, None, :] * hth * eps[:, None, :, :]).sum((1, 2))
    data = (quad - 2.0 * (eps * htd).sum(1)).sum(-1) + deltas.pow(2).sum()
    if reduce is not None:
        data = reduce(data)
    return eps.transpose(1, 2), data.clamp_min(0.0)


@functools.lru_cache(maxsize=64)
def _kron_index(d: int, k: int, device: torch.device):
    """Index maps of :func:`kron_gram`: the pairs i ≤ j of d, and for each entry ((i,k),(j,l))
    of the (dK × dK) result its place in the (pairs of d) × (pairs of K) moment table."""
    def pairs(n):
        i, j = torch.triu_indices(n, n)
        where = torch.zeros(n, n, dtype=torch.long)
        where[i, j] = torch.arange(len(i))
        where[j, i] = torch.arange(len(i))
        return i, j, where
    di, dj, dwhere = pairs(d)
    _, _, kwhere = pairs(k)
    flat = (dwhere[:, None, :, None] * (k * (k + 1) // 2) + kwhere[None, :, None, :]).reshape(-1)
    return di.to(device), dj.to(device), flat.to(device)


def kron_gram(eps: torch.Tensor, problem: TangentProblem) -> torch.Tensor:
    """GᵀG for the rows g_e = ε_e ⊗ f_e: Σ_e (ε_e ε_eᵀ) ⊗ (f_e f_eᵀ).

    Both factors are symmetric, so only the moments Σ_e ε_ei ε_ej f_ek f_el with i ≤ j, k ≤ l
    are computed, one GEMM per block of edges against the problem's cached table of f_ek f_el:
    about a third of the flops of GᵀG. Where that (E, K(K+1)/2) table would be larger than the
    rows of G themselves (many kernels, small d), GᵀG is formed from the rows instead.

    Args:
        eps: (R, E, d) alignment factors.
        problem: the fitting data.

    Returns:
        (R, dK, dK) symmetric PSD.
    """
    r, e, d = eps.shape
    f = problem.features
    k = f.shape[1]
    moments = k + 1 <= 2 * r * d
    if moments:
        di, dj, flat = _kron_index(d, k, eps.device)
        pairs = problem.feature_pairs
    eps_t = eps.transpose(1, 2)
    out = 0.0
    for blk in edge_blocks(e):
        fb = f[blk]
        if moments:
            w = (eps_t[:, di, blk] * eps_t[:, dj, blk]).reshape(-1, fb.shape[0])  # (R·pairs, B)
            out = out + long_matmul(w, pairs[blk])
        else:
            rows = (eps[:, blk, :, None] * fb[None, :, None, :]).reshape(r, fb.shape[0], d * k)
            out = out + rows.transpose(1, 2) @ rows
    out = problem.total(out)                      # one reduction of the (smaller) moment table
    if moments:
        return out.reshape(r, -1)[:, flat].view(r, d * k, d * k)
    return out


def _eps_times_deltas(eps: torch.Tensor, problem: TangentProblem) -> torch.Tensor:
    """GᵀΔ for the rows g_e = ε_e ⊗ f_e: (R, dK, D), from ε (R, E, d)."""
    r, e, d = eps.shape
    w = (eps.transpose(1, 2)[:, :, None, :] * problem.deltas_t[None, None]).reshape(-1, e)
    out = long_matmul(w, problem.features).reshape(r, d, -1, problem.features.shape[1])
    return out.permute(0, 1, 3, 2).reshape(r, -1, out.shape[2])            # (R, d·K, D)


def theta_step(problem: TangentProblem, eps: torch.Tensor, lam: float) -> torch.Tensor:
    """Closed-form Θ for fixed ε (Eq. 7–9 with the smoothness regulariser).

    Args:
        problem: the fitting data.
        eps: (R, E, d) alignment factors.
        lam: λ.

    Returns:
        (R, D, d, K) Θ.
    """
    r, e, d = eps.shape
    f = problem.features
    k = f.shape[1]
    eye_d = torch.eye(d, dtype=f.dtype, device=f.device)
    normal = kron_gram(eps, problem) + lam * torch.kron(eye_d, problem.smooth)
    # a tiny ridge keeps the solve defined when some kernel sees no data
    jitter = 1e-12 * normal.diagonal(dim1=1, dim2=2).sum(-1).clamp_min(1.0)
    normal = normal + jitter[:, None, None] * torch.eye(d * k, dtype=f.dtype, device=f.device)
    sol = torch.linalg.solve(normal, problem.total(_eps_times_deltas(eps, problem)))  # (R, dK, D)
    return sol.reshape(r, d, k, -1).permute(0, 3, 1, 2).contiguous()


def _sym_pow(m: torch.Tensor, power: float) -> torch.Tensor:
    """m^power for a batch of symmetric PSD matrices (eigenvalues floored for stability)."""
    w, v = torch.linalg.eigh(m)
    w = w.clamp_min(w.amax(-1, keepdim=True) * 1e-12 + torch.finfo(m.dtype).tiny)
    return (v * w.pow(power)[..., None, :]) @ v.transpose(-1, -2)


def rebalance(theta: torch.Tensor, eps: torch.Tensor, smooth: torch.Tensor, reduce=None):
    """The exact minimiser of the objective over the gauge H → HA, ε → A⁻¹ε.

    The data term Σ||Hε − Δ||² does not change under any invertible (d × d) A, while Eq. 2 becomes
    λ[tr(W⁻¹C_ε) + tr(W C_θ)] with W = AAᵀ, C_ε = Σ εεᵀ and C_θ = Σ_k Θ^k S Θ^kᵀ. Its minimiser is
    the matrix geometric mean W = C_θ^{-1/2}(C_θ^{1/2} C_ε C_θ^{1/2})^{1/2} C_θ^{-1/2}. Plain
    alternation moves along this flat direction only very slowly; solving it in closed form
    each iteration is what makes ALS converge in tens rather than thousands of iterations.

    Args:
        theta: (R, D, d, K).
        eps: (R, E, d).
        smooth: (K, K).
        reduce: for a share of the edges, the sum over shares of C_ε (None: all edges here).

    Returns:
        (theta A (R, D, d, K), A⁻¹ ε (R, E, d)).
    """
    c_eps = eps.transpose(1, 2) @ eps                                    # (R, d, d)
    if reduce is not None:
        c_eps = reduce(c_eps)
    c_theta = torch.einsum("rkaj,jl,rkbl->rab", theta, smooth, theta)
    ridge = 1e-12 * c_theta.diagonal(dim1=1, dim2=2).sum(-1).clamp_min(1e-300)
    c_theta = c_theta + ridge[:, None, None] * torch.eye(c_theta.shape[-1], dtype=theta.dtype,
                                                          device=theta.device)
    root = _sym_pow(c_theta, 0.5)
    inv_root = _sym_pow(c_theta, -0.5)
    w = inv_root @ _sym_pow(root @ c_eps @ root, 0.5) @ inv_root
    a = _sym_pow(0.5 * (w + w.transpose(-1, -2)), 0.5)
    a_inv = _sym_pow(0.5 * (w + w.transpose(-1, -2)), -0.5)
    theta = torch.einsum("rkaj,rab->rkbj", theta, a)
    eps = (a_inv @ eps.transpose(1, 2)).transpose(1, 2)
    return theta, eps


def regulariser(theta: torch.Tensor, eps: torch.Tensor, smooth: torch.Tensor, lam: float,
                smooth_weight: float = 1.0, reduce=None) -> torch.Tensor:
    """Eq. 2: λ Σ||ε||² + λ Σ_{e,e'} ||H(x̄_e) − H(x̄_e')||²_F.

    Args:
        theta: (R, D, d, K).
        eps: (R, E, d).
        smooth: (K, K) smoothness matrix.
        smooth_weight: scale of the smoothness term (E'/E for a minibatch of E' edges).
        reduce: for a share of the edges, the sum over shares of Σ||ε||² (None: all edges).

    Returns:
        (R,) regulariser.
    """
    smooth_term = torch.einsum("rkaj,jl,rkal->r", theta, smooth, theta)
    eps_term = eps.pow(2).sum((1, 2))
    if reduce is not None:
        eps_term = reduce(eps_term)
    return lam * eps_term + lam * smooth_weight * smooth_term


def random_theta(restarts: int, dim: int, d: int, num_kernels: int, *, dtype, device,
                 generator: torch.Generator) -> torch.Tensor:
    """Random initial Θ for each restart: (R, D, d, K) standard normal."""
    return torch.randn(restarts, dim, d, num_kernels, generator=generator,
                       dtype=dtype).to(device)
