"""The controller's fast step against the previous reference computation.

The reference along a plan is now evaluated from per-segment coefficients (q = a_i + σ b_i,
the timing law on the host for one start time), the tangent space from features scaled by a
positive factor per state, and the limit check from a per-plan flag. These tests compare, on
planted and fitted cases, with the maths the step used before (kept here verbatim): the
minimum-jerk arc-length position p_i + w (p_{i+1} − p_i), the exact features' QR, the gains.
"""
import math

import pytest
import torch

import torchmanifold as tm
from torchmanifold.control import ManifoldController
from torchmanifold.manifold.limits import SOLVER_ATOL, box_step
from torchmanifold.planning.frames import TangentField
from torchmanifold.planning.trajectory import cumulative_length, minimum_jerk


def previous_at(path, duration, t):
    """The previous ``Trajectory.at``: (B, T, D), (B,), (B, S) -> ((B, S, D), (B, S, D))."""
    cum = cumulative_length(path)
    tiny = torch.finfo(path.dtype).tiny
    length = cum[:, -1]
    tau = (t / duration[:, None]).clamp(0.0, 1.0)
    sig, dsig = minimum_jerk(tau)
    s = sig * length[:, None]
    speed = dsig * (length / duration)[:, None]
    idx = torch.searchsorted(cum[:, 1:-1].contiguous(), s.contiguous(), right=True)
    p0, chord = path[:, :-1], path[:, 1:] - path[:, :-1]
    seg = (cum[:, 1:] - cum[:, :-1]).clamp_min(tiny)
    unit = chord / chord.norm(dim=-1, keepdim=True).clamp_min(tiny)

    def pick(x):
        return x.gather(1, idx[..., None].expand(-1, -1, x.shape[-1]))
    w = ((s[..., None] - pick(cum[:, :-1, None])) / pick(seg[..., None])).clamp(0.0, 1.0)
    return pick(p0) + w * pick(chord), pick(unit) * speed[..., None]


def planted_paths(dtype):
    """Three random walks of 9 waypoints in 4-D: one with a repeated waypoint, one of zero
    length."""
    g = torch.Generator().manual_seed(0)
    path = torch.randn(3, 9, 4, generator=g, dtype=torch.float64).cumsum(1)
    path[1, 3] = path[1, 2]
    path[2] = path[2, :1]
    return path.to(dtype)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_trajectory_equals_the_previous_evaluation(dtype):
    tol = dict(atol=1e-12, rtol=1e-12) if dtype == torch.float64 else dict(atol=2e-4, rtol=2e-5)
    path = planted_paths(dtype)
    duration = torch.tensor([1.0, 2.0, 0.5], dtype=dtype)
    traj = tm.time_parameterise(path, duration)
    assert traj.host_duration is None
    t = torch.linspace(-0.1, 2.1, 301, dtype=dtype).expand(3, -1)
    for got, want in zip(traj.at(t), previous_at(path, duration, t)):
        torch.testing.assert_close(got, want, **tol)
    # one duration for all (the host timing law), one path (bisection on the host) and three
    for p in (path[:1], path):
        traj = tm.time_parameterise(p, 1.3)
        assert traj.host_duration == 1.3
        for tt in torch.linspace(-0.1, 1.4, 151, dtype=torch.float64).tolist():
            want = previous_at(p, torch.full((len(p),), 1.3, dtype=dtype),
                               torch.full((len(p), 1), tt, dtype=dtype))
            got = traj.state_at(tt)
            for g_, w_ in zip(got, want):
                torch.testing.assert_close(g_, w_[:, 0], **tol)
            for g_, w_ in zip(traj.at(tt), want):
                torch.testing.assert_close(g_, w_, **tol)
        # (B,) per-trial times take the tensor path and agree with a float time
        ref, vel = traj.state_at(torch.full((len(p),), 0.4, dtype=dtype))
        torch.testing.assert_close(ref, traj.state_at(0.4)[0], **tol)
        torch.testing.assert_close(vel, traj.state_at(0.4)[1], **tol)
    # the ends: at rest, on the first and last waypoints
    q0, v0 = traj.state_at(0.0)
    q1, v1 = traj.state_at(1.3)
    assert torch.equal(q0, path[:, 0]) and float(v0.abs().max()) == 0.0
    torch.testing.assert_close(q1, path[:, -1], **tol)
    assert float(v1.abs().max()) == 0.0
    with pytest.raises(ValueError, match="duration"):
        tm.time_parameterise(path, -1.0)
    with pytest.raises(ValueError, match="duration"):
        tm.time_parameterise(path, math.inf)


def previous_step(ctl, q, t, dt):
    """The previous step's maths for a tracking step (no perturbation, no return to the
    manifold): the reference, the exact features' QR, the gains, the box step."""
    s = ctl.settings
    ref, vel = previous_at(ctl.traj.path, ctl.traj.duration, (t - ctl.t0)[:, None])
    ref, vel = ref[:, 0], vel[:, 0]
    e = ref - q
    h = TangentField(ctl.model, q.dtype, q.device).tangent(q)
    basis = torch.linalg.qr(h)[0]
    e_t = (basis @ (basis.transpose(-1, -2) @ e[..., None])).squeeze(-1)
    e_n = e - e_t
    cap = 1.0 / dt
    k_m = (s.normal_gain * (1.0 + e_n.norm(dim=-1) / ctl.scale)).clamp_max(cap)[:, None]
    u = s.feedforward * vel + min(s.tangent_gain, cap) * e_t + k_m * e_n
    if ctl.lower is not None:
        lower, upper = ctl.lower.to(q), ctl.upper.to(q)
        moved, _ = box_step(q, dt * u, lower, upper, SOLVER_ATOL[q.dtype])
        limited = (moved != q + dt * u).any(-1)
        u = torch.where(limited[:, None], (moved - q) / dt, u)
    return u


def plane_model(dim=4, d=2, seed=0):
    """A planted model whose tangent space is one d-plane A everywhere, with joint limits."""
    g = torch.Generator().manual_seed(seed)
    a = torch.linalg.qr(torch.randn(dim, d, generator=g, dtype=torch.float64))[0]
    centres = torch.randn(8, dim, generator=g, dtype=torch.float64)
    theta = a[:, :, None].expand(dim, d, 8).clone()
    anchors = (a @ torch.randn(d, 50, generator=g, dtype=torch.float64)).T
    lower, upper = anchors.min(0).values - 0.5, anchors.max(0).values + 0.5
    return tm.TangentSpaceModel(centres, 1.5, d, anchors, theta=theta, mean_edge_length=0.2,
                                lower=lower, upper=upper), a


def test_step_on_a_plane_splits_the_error_by_the_plane():
    """Planted: on a plane the on-manifold error is A Aᵀ e; far inside the limits the command
    is feedforward + k_T e_T + k_N (1 + |e_N|/s) e_N."""
    model, a = plane_model()
    ctl = ManifoldController(model, tangent_gain=3.0, normal_gain=10.0, replan_error=100.0)
    start, goal = model.anchors[:1], model.anchors[7:8]
    ctl.reset(start, goal)
    g = torch.Generator().manual_seed(1)
    for t in (0.0, 0.31, 0.5, 0.77, 1.0):
        ref, vel = ctl.reference(t)
        q = ref + 0.05 * torch.randn(1, 4, generator=g, dtype=torch.float64)
        u = ctl.step(q, t, 1e-3)
        e = ref - q
        e_t = e @ a @ a.T
        e_n = e - e_t
        want = vel + 3.0 * e_t + 10.0 * (1.0 + e_n.norm() / 0.2) * e_n
        torch.testing.assert_close(u, want, atol=1e-12, rtol=1e-12)
        torch.testing.assert_close(u, previous_step(ctl, q, t, 1e-3), atol=1e-12, rtol=1e-12)


@pytest.mark.parametrize("trials", [1, 5])
def test_step_equals_the_previous_computation(arm3_setup, trials):
    """Tracking steps near the plan, per-trial start times (a partial replan), and states on a
    joint limit (the general limit path) all give the previous step's command."""
    skill, _, model, start, goal = arm3_setup
    ctl = ManifoldController(model, skill=skill, replan_error=1e3)   # never perturbed
    assert ctl.lower is not None
    ctl.reset(start[:trials], goal[:trials])
    g = torch.Generator().manual_seed(4)
    dt = 2e-3

    def compare(t, q, step=dt):
        u = ctl.step(q, t, step)
        torch.testing.assert_close(u, previous_step(ctl, q, t, step), atol=1e-10, rtol=1e-10)

    for t in torch.linspace(0.0, 1.05, 23).tolist():
        ref, _ = ctl.reference(t)
        compare(t, ref + 0.02 * torch.randn(ref.shape, generator=g, dtype=torch.float64))
    # a long step: K_M = k_N (1 + δ/s) reaches its cap 1/dt for the larger errors
    assert ctl.settings.normal_gain < 1 / 0.045 < ctl.settings.normal_gain * (1 + 0.05 / ctl.scale)
    for t in (0.2, 0.4, 0.6):
        ref, _ = ctl.reference(t)
        for size in (0.001, 0.05):
            compare(t, ref + size * torch.randn(ref.shape, generator=g, dtype=torch.float64),
                    0.045)
    assert int(ctl.replans.sum()) == 0
    if trials > 1:                      # the trials' plans start at different times
        idx = torch.tensor([1, 3])
        ctl._set_rows(idx, ctl.traj.path[idx].flip(1), 0.6, 0.2)
        assert ctl._t0_host is None
        for t in (0.25, 0.5, 0.9):
            ref, _ = ctl.reference(t)
            compare(t, ref + 0.02 * torch.randn(ref.shape, generator=g, dtype=torch.float64))
    # a state on the upper limit of joint 0, pushed outwards: the box step holds that joint
    ref, _ = ctl.reference(0.5)
    q = ref.clone()
    q[:, 0] = ctl.upper[0]
    ctl._plan_inside = True             # (whatever the plan, the state decides)
    compare(0.5, q)
    assert bool(ctl.at_limit.all())


def test_step_in_float32_equals_the_previous_computation(arm3_setup):
    skill, _, model, start, goal = arm3_setup
    ctl = ManifoldController(model, skill=skill)
    ctl.reset(start[:2].float(), goal[:2].float())
    g = torch.Generator().manual_seed(5)
    for t in (0.1, 0.4, 0.8):
        ref, _ = ctl.reference(t)
        q = ref + 0.02 * torch.randn(ref.shape, generator=g)
        torch.testing.assert_close(ctl.step(q, t, 2e-3), previous_step(ctl, q, t, 2e-3),
                                   atol=2e-3, rtol=1e-4)


def test_the_host_bound_of_the_limit_check_is_safe():
    """Where the step skips the limit check by its host bounds, its state and the next one do
    lie strictly inside (lower + atol, upper − atol); and the bounds do skip the usual steps."""
    model, _ = plane_model()
    ctl = ManifoldController(model, replan_error=100.0)
    ctl.reset(model.anchors[:1], model.anchors[7:8])
    assert ctl._plan_inside
    lower, upper = ctl.lower + SOLVER_ATOL[torch.float64], ctl.upper - SOLVER_ATOL[torch.float64]
    g = torch.Generator().manual_seed(3)
    skipped = checked = 0
    for t in torch.linspace(0.0, 1.0, 11).tolist():
        ref, _ = ctl.reference(t)
        for size in (1e-3, 0.05, 0.3, 1.0):
            for dt in (1e-3, 0.02, 0.2):
                q = ref + size * torch.randn(ref.shape, generator=g, dtype=torch.float64)
                q = torch.minimum(torch.maximum(q, ctl.lower), ctl.upper)
                worst = float((ref - q).norm())
                u = ctl.step(q, t, dt)
                if ctl._inside_by_bounds(worst, dt):
                    skipped += 1
                    for x in (q, q + dt * u):
                        assert bool(((x > lower) & (x < upper)).all())
                else:
                    checked += 1
    assert skipped > 10 and checked > 10
