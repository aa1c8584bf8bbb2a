"""The oracle's derivatives: cost, constraint, their gradients and the Lagrangian Hessian of a
batch of states, and the ℓ1 merit function of the line search.

Where the task map is a robot's tip position (:meth:`Robot.position` with a fixed root) its
Jacobian and Hessian come in closed form from one forward pass
(:meth:`Robot.position_derivatives`), and autograd differentiates the cost alone; any other task
map is differentiated with the cost by autograd (:func:`_derivatives`).
"""
from __future__ import annotations

import weakref

import torch

#: robots whose tip position has closed-form derivatives (a fixed root), found once per robot
_CLOSED_FORM: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def derivatives(q: torch.Tensor, cost, task, target: torch.Tensor, lam: torch.Tensor,
                step: float = 1e-7):
    """J (P,), c = f(q) − x (P, m), ∇J (P, D), A = ∂c/∂q (P, m, D) and the Lagrangian Hessian
    W = ∇²(J + λᵀc) (P, D, D) of P states q (P, D) with targets (P, m) and multipliers lam
    (P, m): in closed form for a robot's tip position, else by :func:`_derivatives`."""
    robot = _closed_form_robot(task)
    if robot is None:
        return _derivatives(q, cost, task, target, lam, step)
    p, a, hess = robot.position_derivatives(q)
    j, g, w = _cost_derivatives(q, cost, step)
    w = w + torch.einsum("pk,pkij->pij", lam, hess)
    return j, p - target, g, a, 0.5 * (w + w.transpose(1, 2))


def _closed_form_robot(task):
    """The robot whose :meth:`Robot.position` ``task`` is, if its derivatives come in closed
    form (a fixed root), else None."""
    from ..robots.robot import Robot

    robot = getattr(task, "__self__", None)
    if not isinstance(robot, Robot) or getattr(task, "__func__", None) is not Robot.position:
        return None
    known = _CLOSED_FORM.get(robot)
    if known is None:
        try:
            robot.position_derivatives(torch.zeros(1, robot.dof, dtype=torch.float64))
            known = True
        except ValueError:               # the root moves with q
            known = False
        _CLOSED_FORM[robot] = known
    return robot if known else None


def _cost_derivatives(q: torch.Tensor, cost, step: float):
    """J (P,), ∇J (P, D) and ∇²J (P, D, D) of the cost alone: exact autograd gradients at q and
    at the D points q + h·e_i in one backward pass, the Hessian by their forward differences."""
    p, dim = q.shape
    shifts = torch.eye(dim, dtype=q.dtype, device=q.device) * step
    stacked = torch.cat([q.detach(), (q.detach()[None] + shifts[:, None, :]).reshape(-1, dim)])
    with torch.enable_grad():
        stacked.requires_grad_(True)
        j_all = cost(stacked)
        (grads,) = torch.autograd.grad(j_all.sum(), stacked)
    g = grads[:p]
    hess = ((grads[p:].reshape(dim, p, dim) - g[None]) / step).permute(1, 2, 0)
    return j_all[:p].detach(), g, hess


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
