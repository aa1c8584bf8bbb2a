"""The damped Gauss–Newton step on Θ with ε eliminated (variable projection), §III-C.

Shapes: R restarts, E edges, D state dims, d tangent dims, K kernels.
"""
from __future__ import annotations

import torch

from . import edgewise
from .objective import TangentProblem, add_diagonal, edge_blocks, hth_t, kron_gram, long_matmul, tangents_t


def newton_step(theta: torch.Tensor, eps: torch.Tensor, problem: TangentProblem, lam: float,
                damping: torch.Tensor, cg_iter: int = 10, cg_tol: float = 1e-2) -> torch.Tensor:
    """A damped Gauss–Newton step on Θ with ε eliminated (variable projection).

    Plain alternation crawls along the valley where Hε ≈ Δ and only the regulariser still
    changes: a move of Θ there needs a matching move of ε that the alternation makes one small
    zig-zag at a time. Newton's step on the reduced objective f(Θ) = min_ε L(Θ, ε) takes both at
    once. With ε at its optimum, ∇f = ∂L/∂Θ and the Gauss–Newton Hessian is the Schur complement

        S = I_D ⊗ (GᵀG + λ I_d ⊗ Smooth) − Σ_e P_e ⊗ g_e g_eᵀ,
        P_e = H_e (H_eᵀH_e + λI)⁻¹ H_eᵀ,  g_e = ε_e ⊗ f_e,

    which is never formed: (S + μ·mean diag) δ = −∇f is solved by conjugate gradients from
    products with S (O(E·D·dK) each), preconditioned by its block diagonal I_D ⊗ (GᵀG + ...),
    whose one (dK × dK) inverse serves all D blocks. A product reads V as a tangent
    field (one GEMM), contracts it with ε_e and the rank-d factor U_e of P_e = U_e U_eᵀ edge by
    edge, and maps back with one more GEMM; g_e is never formed either.

    Args:
        theta: (R, D, d, K) current Θ; eps: (R, E, d) its E-step ε.
        problem: the fitting data; lam: λ.
        damping: (R,) Levenberg–Marquardt μ, relative to the mean diagonal.
        cg_iter: conjugate-gradient iterations at most (an inexact Newton step).
        cg_tol: relative residual at which CG stops.

    Returns:
        (R, D, d, K) the candidate Θ + δ.
    """
    grad, apply, precondition = _schur_system(theta, eps, problem, lam, damping)
    x = _conjugate_gradients(apply, precondition, grad, cg_iter, cg_tol)
    return theta + x.reshape(theta.shape)


def _schur_system(theta: torch.Tensor, eps: torch.Tensor, problem: TangentProblem, lam: float,
                  damping: torch.Tensor):
    """The Newton system of :func:`newton_step`, with the shard's sums reduced.

    Returns:
        ``(grad, apply, precondition)``: grad (R, D, dK), ½∇f; ``apply(v)`` the product of the
        damped Schur complement (S + μ·mean diag) with v (R, D, dK); ``precondition(v)`` the
        product with the inverse of its block diagonal.
    """
    r, dim, d, k = theta.shape
    f, smooth = problem.features, problem.smooth
    e, dk = f.shape[0], d * k
    eye_d = torch.eye(d, dtype=f.dtype, device=f.device)
    h_t = tangents_t(theta, f)                                            # (R, D, d, E)
    chol = edgewise.cholesky(add_diagonal(hth_t(h_t), lam))
    # P_e = H (HᵀH + λI)⁻¹ Hᵀ = U Uᵀ with U = H L⁻ᵀ: each row of H solved against L
    u_t = edgewise.solve_lower(chol[:, None], h_t)                       # (R, D, d, E)
    eps_t = eps.transpose(1, 2).contiguous()                              # (R, d, E)
    resid_t = (h_t * eps_t[:, None]).sum(2) - problem.deltas_t            # (R, D, E)
    reg = lam * torch.kron(eye_d, smooth)
    block = kron_gram(eps, problem) + reg                                 # (R, dK, dK)
    scale = block.diagonal(dim1=1, dim2=2).mean(-1)
    block = block + (damping * scale)[:, None, None] * torch.eye(dk, dtype=f.dtype, device=f.device)
    # the preconditioner as an explicit inverse: one small GEMM per CG step instead of two
    # triangular solves
    block_inv = torch.cholesky_inverse(torch.linalg.cholesky_ex(block)[0])

    # the products run over blocks of edges (:data:`objective.EDGE_BLOCK`)
    blocks = edge_blocks(e)

    def times_g(w_t, blk):              # Σ_{e in blk} w_e g_eᵀ for w (R, D, |blk|) -> (R, D, dK)
        b = (w_t[:, :, None, :] * eps_t[:, None, :, blk]).reshape(r * dim * d, -1)
        return long_matmul(b, f[blk]).reshape(r, dim, dk)

    # sharded: the lead share adds the terms that are not sums over edges, then one reduction
    grad = theta.reshape(r, dim, dk) @ reg                                # (R, D, dK), ½∇f
    if not problem.lead:
        grad = torch.zeros_like(grad)
    for blk in blocks:
        grad = grad + times_g(resid_t[..., blk], blk)
    grad = problem.total(grad)

    def apply(v):                       # S v for v (R, D, dK)
        out = v @ block if problem.lead else torch.zeros_like(v)
        for blk in blocks:
            a = tangents_t(v.reshape(r, dim, d, k), f[blk])               # V as a field: (R, D, d, B)
            w = (a * eps_t[:, None, :, blk]).sum(2)                       # V g_e: (R, D, B)
            c = (u_t[..., blk] * w[:, :, None]).sum(1)                    # Uᵀ V g_e: (R, d, B)
            out = out - times_g((u_t[..., blk] * c[:, None]).sum(2), blk)  # P_e V g_e g_eᵀ
        return problem.total(out)

    def precondition(v):
        return v @ block_inv

    return grad, apply, precondition


def _conjugate_gradients(apply, precondition, grad: torch.Tensor, cg_iter: int,
                         cg_tol: float) -> torch.Tensor:
    """x (R, D, dK) with apply(x) ≈ −grad by preconditioned conjugate gradients, each restart
    its own system; stops after ``cg_iter`` iterations or once every restart's residual is at
    most ``cg_tol`` times its ||grad||."""
    tiny = torch.finfo(grad.dtype).tiny
    x = torch.zeros_like(grad)
    res = -grad
    z = precondition(res)
    direction = z
    rz = (res * z).sum((1, 2))
    target = cg_tol * grad.flatten(1).norm(dim=1)
    for _ in range(cg_iter):
        sd = apply(direction)
        alpha = rz / (direction * sd).sum((1, 2)).clamp_min(tiny)
        x = x + alpha[:, None, None] * direction
        res = res - alpha[:, None, None] * sd
        if bool((res.flatten(1).norm(dim=1) <= target).all()):
            break
        z = precondition(res)
        rz_new = (res * z).sum((1, 2))
        direction = z + (rz_new / rz.clamp_min(tiny))[:, None, None] * direction
        rz = rz_new
    return x

__all__ = ["newton_step"]
