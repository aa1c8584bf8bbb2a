"""Generating motions from a manifold learnt from demonstrations (§VIII-D, Figs. 29–31).

A new start is first projected onto the manifold from its nearest training state (§IV-C; for
the walk one iteration, see ``DemonstrationPlanner._project``); the motion runs from the start
to its projection (the reactive return of Fig. 5) and on along the manifold from the
projection to the goal. A new goal is projected likewise: the motion runs on the manifold from
the start to the goal's projection, and a last segment leaves the manifold to the goal itself.

How the on-manifold part is generated (``GenerationSettings.method``):

- ``"walk"`` (the default; d = 1): walking on the manifold along the learnt tangent field, in
  Algorithm 1's steps of length ℓ (the model's mean edge length). Per step the learnt tangent
  H(q) is normalised and *oriented by the demonstrations' direction of motion* — a d = 1
  tangent has no sign of its own, and Algorithm 1's choice (the direction to the other end
  projected onto the tangent) points the wrong way wherever a demonstration winds away from its
  goal (LASA's Snake, Sine, W, N, Z, G, J, Leaf shapes); the sign is taken from the learnt
  tangent at the training state the walk was last projected from, oriented once along its
  demonstration (the state ``ORIENT_WINDOW`` samples later minus the one as many earlier);
  where that training state lies on another demonstration than the previous one and its
  tangent points head-on back along the last step (cos < −``HEAD_ON``: a demonstration that
  crosses the others the other way, like Saeghe's loop), the walk keeps its heading instead.
  After the step the point is projected back onto the
  manifold from its nearest training state a by the paper's update q ← a + u uᵀ(q − a) (§IV-C,
  one iteration, α = 1, u the unit learnt tangent at a). The walk stops within ℓ of the target
  (or where it passes its closest point inside ``join_radius`` × ℓ) and is joined to it; it is
  resampled to T waypoints. All queries step together, in torch on their device
  (:mod:`.walk`). The learnt model gives every direction of the
  motion; the training states serve as the projection's anchors and, through their order, the
  orientation. Without the re-projection (the field's integral curve from the projected start
  alone, with a Heun corrector) the walk left the tube on Snake, Sine, Leaf_1 and even Angle
  at K = 5; only pick_place kept to it. Where the learnt tangent is far off the
  demonstrations' direction the walk stalls or oscillates between neighbouring anchors: at
  K = 5 on Snake, WShape, Sharpc, Saeghe (10 % of Snake's training states are off by > 55°);
  at K = 20 without the head-on rule where a demonstration loops back through the others
  (Saeghe, 8 of 36 Table IV motions; 34 with it). A walk that does not arrive within ``step_cap``
  is cut at its safe state — the first point, before it left the data's support (``support`` ×
  ℓ from every training state), where it was closest to its target along the demonstrations —
  and (``recover``, the default) continued from there along the shortest path through the
  demonstrations to the target; its ``reason`` says why the walk failed ("left the support",
  "oscillation", "max iterations"; :mod:`.arrival`). A start far from the data is projected no
  farther than the support radius along its nearest training state's tangent, so that no motion
  starts on a tangent line running off the data.
- ``"graph"``: **demonstration replay**, not generation from the learnt model: the shortest
  path through the neighbourhood graph of the training data (temporal links along each
  demonstration plus nearest-neighbour links between them) from the training state nearest the
  projected start to the one nearest the goal, resampled to T waypoints between the exact ends.
  The learnt model is used only to project the start. Optionally (``max_iter`` > 0) that path
  is then optimised as a geodesic of the learnt field (:func:`~.geodesic.optimise_path` with
  its moves clipped to a trust region): with a field that is off by 10–20° in places and
  branches of a winding curve passing near each other, the length term pulls such paths across
  the tube. The search runs in torch on the queries' device (:mod:`.replay`).

``tm.geodesic`` (Algorithm 1 + the geodesic solver) is the third way; it shortcuts winding
curves for the reason above.
"""
from __future__ import annotations

import math
from dataclasses import replace

import torch

from .._checks import check_states
from .._ops import nearest, row_dot
from ..manifold.model import TangentSpaceModel
from .frames import TangentField
from .geodesic import GeodesicSettings, optimise_path
from .steps import manifold_error
from .projection import nearest_anchor, projection
from .arrival import ARRIVED, demonstration_times, recover
from .blend import WEIGHT_FLOOR, blend_paths, demonstration_spread, nearest_per_demonstration
from .generation import METHODS, Generation, GenerationSettings  # noqa: F401  (re-exported)
from .replay import replay_links, replay_nodes
from .trajectory import path_length, resample_path
from .walk import HEAD_ON, WalkTables, joined  # noqa: F401  (HEAD_ON: see above)
from .walk import walk as walk_along

ORIENT_WINDOW = 3    # samples each way that orient a training state's tangent


class DemonstrationPlanner:
    """Plans motions on a manifold learnt from demonstrations, batched over queries (see the
    module docstring for the methods), in torch on the device of the queries.

    Args:
        model: the fitted model (its anchors are the training states).
        data: the training data the model was fitted on (``.q`` (N, D) equal to the model's
            anchors, ``.traj`` (N,) demonstration ids for the temporal links).
        settings: :class:`GenerationSettings`; keyword overrides replace fields.
        speed: (N,) the demonstrated speed at the training states (e.g.
            ``skill.speeds(per_demo)`` beside ``skill.dataset(per_demo=...)``): motions are
            then timed (``Generation.timed``); None: untimed.

    Raises:
        ValueError: a model that is not a :class:`TangentSpaceModel`, data that are not its
            training data, a ``speed`` that is not (N,) finite and >= 0, or bad settings.
    """

    def __init__(self, model: TangentSpaceModel, data, settings: GenerationSettings | None = None,
                 *, speed=None, **overrides):
        if not isinstance(model, TangentSpaceModel):
            raise ValueError(f"model: expected a TangentSpaceModel, got {type(model).__name__}")
        self.settings = replace(settings or GenerationSettings(), **overrides)
        q = torch.as_tensor(data.q, dtype=torch.float64)
        if q.shape != model.anchors.shape or not torch.allclose(q, model.anchors.double().cpu()):
            raise ValueError("data: expected the training data the model was fitted on "
                             f"(states equal to model.anchors {tuple(model.anchors.shape)})")
        self.model = model
        self._traj = torch.as_tensor(data.traj)
        self._anchors = q
        self._demo_ids = torch.unique(self._traj, return_inverse=True)[1]
        self._anchor_tangents = self._oriented_tangents()
        n, ids = len(q), self._demo_ids
        seg = (q[1:] - q[:-1]).norm(dim=-1) * (self._traj[1:] == self._traj[:-1])
        self._longest = float(torch.zeros(int(ids.max()) + 1, dtype=q.dtype)
                              .index_add_(0, ids[1:], seg).max()) if n > 1 else 0.0
        self._cache: dict = {}
        self._speed = None
        if speed is not None:
            v = torch.as_tensor(speed, dtype=torch.float64)
            if v.shape != (n,) or not bool(torch.isfinite(v).all()) or bool((v < 0).any()):
                raise ValueError(f"speed: expected ({n},) finite speeds >= 0 at the training "
                                 f"states, got shape {tuple(v.shape)}")
            self._speed = v
            self._floor = self.settings.min_speed * max(float(v.median()), 1e-12)

    @property
    def spread(self) -> float:
        """The demonstrations' spread in data units (:func:`~.blend.demonstration_spread`;
        computed on first use): the unit of ``GenerationSettings.blend``'s width; the mean edge
        length ℓ where the data hold a single demonstration (the blend is then that one)."""
        if "spread" not in self._cache:
            count = int(self._demo_ids.max()) + 1
            self._cache["spread"] = (demonstration_spread(self._anchors, self._demo_ids, count)
                                     or self.model.mean_edge_length)
        return self._cache["spread"]

    def _oriented_tangents(self) -> torch.Tensor:
        """(N, D) the unit learnt tangent at every training state (d = 1: its first column),
        oriented along its demonstration's motion (:meth:`_directions`); d = 1 tangents have
        no sign of their own."""
        q = self._anchors
        with torch.no_grad():
            u = TangentField(self.model, torch.float64, "cpu").tangent(q)[..., 0]
        motion = self._directions()
        u = u * torch.rsqrt(row_dot(u, u).clamp_min(torch.finfo(u.dtype).tiny))[:, None]
        return u * torch.where(row_dot(u, motion) < 0, -1.0, 1.0)[:, None]

    def _directions(self) -> torch.Tensor:
        """(N, D) every training state's demonstration's direction of motion there, a unit
        vector: the state ``ORIENT_WINDOW`` samples later minus the one as many earlier, in
        data.traj order, within the demonstration (one sample each way is fooled by the little
        hooks some recordings start with; 0 for a demonstration of one state)."""
        q, traj = self._anchors, self._traj
        n = len(q)
        i = torch.arange(n)
        succ, pred = i.clone(), i.clone()
        for _ in range(ORIENT_WINDOW):
            nxt, prv = (succ + 1).clamp(max=n - 1), (pred - 1).clamp(min=0)
            succ = torch.where(traj[nxt] == traj, nxt, succ)
            pred = torch.where(traj[prv] == traj, prv, pred)
        motion = q[succ] - q[pred]
        return motion * torch.rsqrt(row_dot(motion, motion).clamp_min(
            torch.finfo(motion.dtype).tiny))[:, None]

    def _own_tangents(self) -> torch.Tensor:
        """(N, D) the directions a walk kept to its demonstration projects along: the oriented
        learnt tangent where it is within arccos ``HEAD_ON`` of its demonstration's direction of
        motion, that direction where it is farther off (a demonstration of one state has
        none: its learnt tangent)."""
        u, m = self._anchor_tangents, self._directions()
        off = (row_dot(u, m) < HEAD_ON) & (row_dot(m, m) > 0)
        return torch.where(off[:, None], m, u)

    def _on(self, what: str, device):
        """The walk's tables (``"walk"``; ``"walk_own"``: a walk kept to its demonstration's,
        along :meth:`_own_tangents`), the replay graph's links (``"links"``) or the
        recovery's (``"recovery"``: temporal links and links no longer than the support radius,
        so that a recovered motion does not hop across the data) on a device, built on first
        use and cached."""
        key = (what, str(device))
        if key not in self._cache:
            anchors = self._anchors.to(device)
            if what in ("walk", "walk_own"):
                field_ = TangentField(self.model, torch.float64, device)
                tangents = self._anchor_tangents if what == "walk" else self._own_tangents()
                self._cache[key] = WalkTables.build(
                    field_, anchors, tangents.to(device), self._demo_ids.to(device),
                    self.settings.support * self.model.mean_edge_length)
            elif what == "recovery":         # temporal links and links within the support
                self._cache[key] = replay_links(
                    anchors, self._traj, neighbours=1, cross_weight=1.0,
                    radius=self.settings.support * self.model.mean_edge_length)
            else:
                st = self.settings
                self._cache[key] = replay_links(anchors, self._traj, neighbours=st.neighbours,
                                                radius=st.radius, cross_weight=st.cross_weight)
        return self._cache[key]

    # ------------------------------------------------------------------ pieces
    def graph_paths(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Initial paths through the training data, resampled: (B, D), (B, D) -> (B, T, D)
        with the exact ends."""
        anchors = self._anchors.to(start)
        idx = replay_nodes(self._on("links", start.device), len(anchors),
                           nearest(start, anchors)[1], nearest(goal, anchors)[1],
                           trees=self._cache.setdefault(("trees", str(start.device)), {}))
        polyline = torch.cat([start[:, None], anchors[idx], goal[:, None]], 1)
        return resample_path(polyline, self.settings.num_points)

    def walk(self, start: torch.Tensor, target: torch.Tensor, own: torch.Tensor | None = None
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Walk on the manifold from start to target along the learnt tangent field (d = 1).

        Per step, for every query still walking: the learnt tangent H(q) at the current point,
        normalised and oriented like the (oriented) learnt tangent of the training state q was
        last projected from; a step of length ``step`` × ℓ along it to p; then the paper's
        projection update from p's nearest training state a, q ← a + u uᵀ(p − a) with u the unit
        learnt tangent at a (one iteration of §IV-C with α = 1), which keeps the walk on the
        learnt manifold near the data despite the field's error.
        A query stops when it comes within ℓ of its target, or when its distance to the target
        grows again inside ``join_radius`` × ℓ (it passed its closest point), and is joined to
        the target; one that has not stopped after ``step_cap`` × the longest demonstration's
        length has failed: it is cut at its safe state and recovered along the demonstrations
        (:func:`~.arrival.recover`). See :func:`~.walk.walk`.

        Args:
            start: (B, D) on-manifold starts; target: (B, D) on-manifold targets.
            own: None, or (B,) int64 demonstration indices (0..S−1, in the order of the
                sorted ``data.traj`` ids): walk b then projects only from that
                demonstration's training states, so that it follows that demonstration; kept
                to it, it cannot hop where the learnt tangent is far off that demonstration,
                so there (more than arccos ``HEAD_ON`` apart) it projects along and steps along
                the demonstration's own direction of motion instead (``_own_tangents``;
                projected across its demonstration, it would slide to the support limit and
                stall).

        Returns:
            ((B, T, D) paths resampled to T waypoints, (B,) converged, (B,) steps taken,
            (B,) status codes of :data:`~.arrival.REASONS`).

        Raises:
            ValueError: a model with d != 1.
        """
        if self.model.d != 1:
            raise ValueError(f"walk: expected a model with d = 1 (a curve), got d = {self.model.d}; "
                             "use method='graph' or tm.geodesic")
        st = self.settings
        ell = self.model.mean_edge_length
        h_len = st.step * ell
        cap = max(1, math.ceil(st.step_cap * self._longest / h_len))
        tables = self._on("walk" if own is None else "walk_own", start.device)
        points, end, k = walk_along(tables, start, target, h_len=h_len, ell=ell,
                                    join_radius=st.join_radius, cap=cap, own=own)
        path, converged, steps = joined(points, end, k, cap, target, st.num_points)
        status = torch.zeros_like(steps)                 # ARRIVED
        if not bool(converged.all()):                    # one host read, in the walk's dtype
            failed = (~converged).nonzero()[:, 0]
            cut_path, code, cut = recover(
                points[failed], self._anchors.to(points), self._on("recovery", start.device),
                target[failed].to(points), support=st.support * ell,
                num_points=st.num_points, replay=st.recover)
            path[failed], status[failed], steps[failed] = cut_path.to(path), code, cut
            converged[failed] = st.recover
        return path, converged, steps, status

    def geodesics(self, start: torch.Tensor, goal: torch.Tensor,
                  own: torch.Tensor | None = None):
        """On-manifold paths from start to goal (both on the manifold) by ``settings.method``:
        ((B, T, D) paths, (B,) converged, (B,) steps or iterations, (B,) manifold error, (B,)
        status codes); ``own``: see :meth:`walk` (``"walk"`` only)."""
        with torch.no_grad():
            field_ = TangentField(self.model, start.dtype, start.device)
            if self.settings.method == "walk":
                path, converged, iterations, status = self.walk(start, goal, own)
            elif self.settings.max_iter > 0:
                st = self.settings
                path, converged, iterations = optimise_path(
                    field_, self.graph_paths(start, goal),
                    GeodesicSettings(num_points=st.num_points, max_iter=st.max_iter, tol=st.tol),
                    trust=st.trust, length_steps=st.length_steps)
            else:
                path = self.graph_paths(start, goal)
                converged = torch.ones(len(start), dtype=torch.bool, device=start.device)
                iterations = torch.zeros(len(start), dtype=torch.long, device=start.device)
            if self.settings.method != "walk":
                status = torch.full((len(start),), ARRIVED, dtype=torch.long,
                                    device=start.device)
            error = manifold_error(field_, path)
        return path, converged, iterations, error, status

    # ------------------------------------------------------------------ public
    def from_start(self, start, goal) -> Generation:
        """Motions from new starts: project each start, then the on-manifold path to the goal.

        Args:
            start: (B, D) new starts (off the manifold, typically); goal: (B, D) or (D,) goals
                on the manifold (the demonstrations' end).
        """
        start = check_states("start", start, self.model.dim)
        goal = self._broadcast("goal", goal, start)
        if self.settings.blend > 0 and self.settings.method == "walk":
            return self._blended(start, goal)
        projected, distance, proj_ok = self._project(start)
        parts = self.geodesics(projected, goal)
        return self._generation(torch.cat([start[:, None], parts[0]], 1), projected, distance,
                                proj_ok, *parts)

    def _blended(self, start: torch.Tensor, goal: torch.Tensor) -> Generation:
        """``from_start`` with ``blend`` > 0 (:mod:`.blend`): ``geodesic`` is the blended
        motion, ``projected`` the weighted mean of the demonstrations' nearest training states,
        ``converged`` that every walk arrived (or was recovered), ``status`` the largest code
        of the walks of weight >= WEIGHT_FLOOR."""
        b, dim = start.shape
        count = int(self._demo_ids.max()) + 1
        anchors = self._anchors.to(start)
        dist, j = nearest_per_demonstration(start, anchors, self._demo_ids.to(start.device),
                                            count)
        origins = anchors[j].reshape(b * count, dim)
        own = torch.arange(count, device=start.device).repeat(b)
        path, converged, iterations, _, status = self.geodesics(
            origins, goal.repeat_interleave(count, 0), own)
        paths = path.reshape(b, count, -1, dim)
        motion, w = blend_paths(start, paths, dist, self.settings.blend * self.spread)
        projected = (w[..., None] * anchors[j]).sum(1)
        with torch.no_grad():
            error = manifold_error(TangentField(self.model, start.dtype, start.device), motion)
        heavy = w >= WEIGHT_FLOOR
        return self._generation(
            torch.cat([start[:, None], motion], 1), projected, (start - projected).norm(dim=-1),
            torch.ones(b, dtype=torch.bool, device=start.device), motion,
            converged.reshape(b, count).all(1), iterations.reshape(b, count).amax(1), error,
            torch.where(heavy, status.reshape(b, count), 0).amax(1))

    def to_goal(self, start, goal) -> Generation:
        """Motions to new goals: the on-manifold path from the start to each goal's projection,
        then on to the goal.

        Args:
            start: (B, D) or (D,) starts on the manifold; goal: (B, D) new goals.
        """
        goal = check_states("goal", goal, self.model.dim)
        start = self._broadcast("start", start, goal)
        projected, distance, proj_ok = self._project(goal)
        parts = self.geodesics(start, projected)
        return self._generation(torch.cat([parts[0], goal[:, None]], 1), projected, distance,
                                proj_ok, *parts)

    def _generation(self, trajectory, projected, distance, proj_ok, path, converged,
                    iterations, error, status) -> Generation:
        """The :class:`Generation` of whole motions, timed where the planner has speeds."""
        timed = None
        if self._speed is not None:
            timed = demonstration_times(trajectory, self._anchors.to(trajectory),
                                        self._speed.to(trajectory), self._floor)
        return Generation(trajectory, path, projected, distance, converged & proj_ok,
                          iterations, error, path_length(trajectory), timed, status)

    def _project(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """New starts (goals) onto the manifold: ((B, D) projections, (B,) distances, (B,)
        converged).

        ``"walk"``: the way the walk projects after every step — from the nearest training
        state a, q' = a + u uᵀ(q − a) with u the unit learnt tangent at a (§IV-C, one iteration,
        α = 1), the offset uᵀ(q − a) clamped to ± the support radius (a start far from the data
        is not carried along a tangent line off it); the walk's own re-projections then keep
        it on the manifold. This costs a few operations where the iterated
        :func:`~.projection.projection` takes 3–10 iterations of its path solver. On the
        Table IV queries (≤ 2 % of the extent off a demonstration) the two differ by less than
        ℓ in 60 of the 62 sets of starts or goals, by 2.7 ℓ at most (Trapezoid's large goal
        changes), ℓ being about 1 % of a demonstration's length. ``"graph"``:
        :func:`~.projection.projection` from the nearest training state, as the paper does (the
        re-anchoring that makes ``tm.project`` idempotent is not needed for a one-off start and
        doubles its cost).
        """
        if self.settings.method == "walk":
            anchors = self._anchors.to(q)
            j = nearest(q, anchors)[1]
            a, u = anchors[j], self._anchor_tangents.to(q)[j]
            reach = self.settings.support * self.model.mean_edge_length   # within the support
            out = a + u * row_dot(q - a, u).clamp(-reach, reach)[:, None]
            return out, (q - out).norm(dim=-1), torch.ones(len(q), dtype=torch.bool,
                                                          device=q.device)
        proj = projection(self.model, q, nearest_anchor(self.model, q),
                          max_iter=self.settings.projection_iter,
                          tol=self.settings.projection_tol * self.model.mean_edge_length)
        return proj.q, proj.distance, proj.converged

    def _broadcast(self, name: str, x, like: torch.Tensor) -> torch.Tensor:
        """One (D,) state for every query, or (B, D) states matching ``like``."""
        if isinstance(x, torch.Tensor) and x.dim() == 1:
            x = x.to(like)[None].expand(like.shape[0], -1).contiguous()
        return check_states(name, x, self.model.dim, like=like,
                            like_name="goal" if name == "start" else "start")


__all__ = ["DemonstrationPlanner", "Generation", "GenerationSettings"]
