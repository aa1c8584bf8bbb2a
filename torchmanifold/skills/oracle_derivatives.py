"""The oracle's derivatives: cost, constraint, their gradients and the Lagrangian Hessian of a
batch of states, and the ℓ1 merit function of the line search."""
from __future__ import annotations

import torch


def _derivatives(q: torch.Tensor, cost, task, target: torch.Tensor, lam: torch.Tensor,
                 step: float = 1e-7):
    """Cost, constraint, their first derivatives and the Lagrangian Hessian in one backward pass.

    The rows of the batch are independent, so one backward pass through a stacked batch gives
    every gradient at once: m copies of q pick out the rows of A = ∂c/∂q, one copy gives ∇J, and
    the D points q + h·e_i give ∇(J + λᵀc), whose differences from ∇(J + λᵀc)(q) are the columns
    of the Hessian W (relative error ≈ 1e-7, which leaves Newton's convergence intact; the
    gradients that decide optimality are exact). That is one forward and one backward pass
    through the kinematics instead of 1 + m + D sequential (and double) backward passes.

    Args:
        q: (P, D) points; target: (P, m); lam: (P, m) multiplier estimates.

    Returns:
        J (P,), c (P, m), ∇J (P, D), A (P, m, D), W = ∇²(J + λᵀc) (P, D, D).
    """
    p, dim = q.shape
    m = target.shape[1]
    shifts = torch.eye(dim, dtype=q.dtype, device=q.device) * step            # (D, D)
    stacked = torch.cat([q.detach().repeat(m + 1, 1),                          # (m + 1) P rows
                         (q.detach()[None] + shifts[:, None, :]).reshape(-1, dim)])
    with torch.enable_grad():
        stacked.requires_grad_(True)
        j_all = cost(stacked)
        c_all = task(stacked) - target.repeat(m + 1 + dim, 1)
        pick = torch.eye(m, dtype=q.dtype, device=q.device).repeat_interleave(p, dim=0)
        total = ((c_all[:m * p] * pick).sum() + j_all[m * p:(m + 1) * p].sum()
                 + (j_all[(m + 1) * p:] + (c_all[(m + 1) * p:] * lam.repeat(dim, 1)).sum(-1)).sum())
        (grads,) = torch.autograd.grad(total, stacked)
    a = grads[:m * p].reshape(m, p, dim).transpose(0, 1)
    grad_j = grads[m * p:(m + 1) * p]
    grad_l = grad_j + (a * lam[:, :, None]).sum(1)
    g_shift = grads[(m + 1) * p:].reshape(dim, p, dim)
    hess = ((g_shift - grad_l[None]) / step).permute(1, 2, 0)                # column i: ∂∇L/∂q_i
    hess = 0.5 * (hess + hess.transpose(1, 2))
    return (j_all[m * p:(m + 1) * p].detach(), c_all[m * p:(m + 1) * p].detach(), grad_j,
            a, hess)


def _merit(q, cost, task, target, rho):
    with torch.no_grad():
        return cost(q) + rho * (task(q) - target).abs().sum(-1)
