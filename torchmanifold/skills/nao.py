"""NAO's skills (§VII): quasi-static walking steps and balancing on one leg.

Every pose is solved by the oracle (:mod:`.oracle`, min J(q) s.t. f(q) = x within the URDF's
joint limits) in the stance sole's frame, the world of a standing robot (:mod:`..robots.nao`).
The cost terms are the paper's (§VII-A1), each a smooth square:

- ``flat``: the swing sole's x and y axes horizontal, R[2,0]² + R[2,1]² (rad²);
- ``upright``: the torso's z axis vertical, R[0,2]² + R[1,2]² (rad²);
- ``pelvis``: the pelvis (midpoint of the hip joints) over the centre of the stance sole's
  support polygon, ||Δxy||² in cm²;
- ``com`` (balance, §VII-C's stability cost): the CoM's ground projection over that centre, cm²;
- ``posture``: w ||q − q_home||², q_home the paper's initial pose with slightly bent knees
  (w = 0.01 for walking; balance: w = 0.3 towards its balanced start pose, see
  :data:`W_POSTURE_BALANCE`).
  The four task terms leave two directions free (the pelvis height, the swing foot's yaw); this
  small pull towards the start pose of the paper's local optimiser makes the optimum unique, so
  that the solutions form one smooth manifold.

The swing foot's target is the equality constraint f(q) = x (the sole origin in the stance sole
frame, metres), the other terms are the cost.

Walking (``nao_walk_left``: the left foot swings over the right stance foot; ``nao_walk_right``
the mirror). A step goes from a random start to a random goal on the ground: its **swing** phase
is 10 poses whose swing foot follows the straight line start → goal with a height
apex · sin(π s), s = 0, 1/9, ..., 1, apex random in [1, 4] cm, with the pelvis over the stance
foot; its **weight shift** is 10 double-support poses with the swing foot held at the goal and
the pelvis moving evenly from over the stance sole to over the new one. The shift's task is the
swing foot *and* the pelvis target (m = 5, both constraints): the pelvis target moves along the
shift, so it cannot be a fixed cost. The two phases are two skills, learnt separately.

Balance (``nao_balance``, §VII-C): standing on the left foot, swing (right) foot targets uniform
in x ∈ [−20, 20], y ∈ [−20, −5], z ∈ [0, 15] cm from the stance sole, cost flat + upright + com +
posture; unreachable targets (no feasible converged start) and poses whose task terms cost more
than ``MAX_BALANCE_COST`` or that are not statically stable are discarded.
"""
from __future__ import annotations

import warnings

import torch

from .._checks import check_matrix
from ..robots import load_robot
from ..robots.nao import in_frame, sole_polygon, stance_com, static_stability
from .cache import StreamFiles, digest, fingerprint_map, probe_generator, probe_states
from .generate import chunk_generator, run_stream
from .nao_steps import POINTS_PER_PHASE, StepPlan, other_sole, plan_of, step_plans
from .oracle import OracleSolution
from .oracle_settings import OracleSettings
from .skill import Skill, SkillData

__all__ = ["HOME", "NaoWalk", "NaoBalance", "nao_walk_left", "nao_walk_right", "nao_balance"]

#: the paper's initial pose: knees slightly bent, feet flat and parallel, torso upright (rad)
KNEE_BEND = 0.35
HOME = (0.0, 0.0, -KNEE_BEND, 2 * KNEE_BEND, -KNEE_BEND, 0.0,
        0.0, -KNEE_BEND, 2 * KNEE_BEND, -KNEE_BEND, 0.0)
#: the balance oracle's starts: HOME rolled about the ankles (0.36 rad, LHipRoll's limit is
#: −0.38) so that the CoM is over the left sole, the right foot flat, and once more with the
#: right knee bent (foot 3 cm up). From HOME itself, 5 cm of CoM offset, the SQP mostly stalls.
BALANCE_ROLL = 0.36
W_POSTURE = 0.01
CM = 100.0                       # the pelvis and CoM terms are in cm² (metres × CM)
BALANCE_BOX = ((-0.20, 0.20), (-0.20, -0.05), (0.0, 0.15))
# balance: a stronger pull, towards the balance start pose (:func:`balance_starts`, CoM over the
# stance sole) rather than HOME. With 0.01 the optimal poses change steeply and unevenly with the
# target (10 % of nearest-neighbour pairs over 30 rad/m; held-out tangent error 1.4e-2 at d = 3
# from 200 poses), too rough a manifold to learn from 500 poses; 1.0 towards HOME smooths it
# (2.3e-3) but fights the CoM term and tilts the torso by up to 0.25 rad at ordinary targets.
W_POSTURE_BALANCE = 0.3
MAX_BALANCE_COST = 0.1           # flat + upright + com above this: a bad optimum, discarded
STABILITY_MARGIN = 0.005         # m inside the support polygon
NAO_ORACLE = OracleSettings(starts=1, max_iter=60, neighbour_starts=3)
STEP_CHUNK = 8                   # walking steps per chunk of oracle work (80 poses per phase)


def _hips(frames) -> torch.Tensor:
    return 0.5 * (frames["LHip"][:, :3, 3] + frames["RHip"][:, :3, 3])


class _Terms:
    """The cost terms of one stance/swing pair (the frame terms from one FK pass; the CoM term
    takes its own)."""

    def __init__(self, robot, stance: str, swing: str, posture: float = W_POSTURE):
        self.robot, self.stance, self.swing, self.posture = robot, stance, swing, posture
        self.centre = sole_polygon(robot, stance).mean(0)               # (2,) polygon centre
        self.home = torch.tensor(HOME, dtype=torch.float64)

    def frames(self, q):
        return in_frame(self.robot, q, [self.swing, "torso", "LHip", "RHip"], self.stance)

    def swing_position(self, q):
        """(B, 3) the swing sole's origin in the stance sole frame."""
        return in_frame(self.robot, q, [self.swing], self.stance)[self.swing][:, :3, 3]

    def pelvis(self, q):
        """(B, 2) the pelvis' ground projection in the stance sole frame."""
        return _hips(in_frame(self.robot, q, ["LHip", "RHip"], self.stance))[:, :2]

    def squares(self, q, pelvis: bool, com: bool):
        f = self.frames(q)
        rs, rt = f[self.swing][:, :3, :3], f["torso"][:, :3, :3]
        out = {"flat": rs[:, 2, 0].pow(2) + rs[:, 2, 1].pow(2),
               "upright": rt[:, 0, 2].pow(2) + rt[:, 1, 2].pow(2),
               "posture": self.posture * (q - self.home.to(q)).pow(2).sum(-1)}
        c = self.centre.to(q)
        if pelvis:
            out["pelvis"] = (CM * (_hips(f)[:, :2] - c)).pow(2).sum(-1)
        if com:
            out["com"] = (CM * (stance_com(self.robot, q, self.stance)[:, :2] - c)).pow(2).sum(-1)
        return out


class NaoWalk(Skill):
    """One phase of NAO's stepping skill (swing or weight shift) for one swing leg.

    ``dataset(n)`` solves ⌈n / 10⌉ random steps and returns n of their poses; consecutive poses
    of a step share a trajectory id, so the neighbourhood graph links them. :meth:`phase_skill`
    gives the other phase; :meth:`steps` solves both phases of the same random steps.

    Args:
        swing: ``"l_sole"`` or ``"r_sole"``; phase: ``"swing"`` or ``"shift"``.
    """

    def __init__(self, swing: str = "l_sole", phase: str = "swing", name: str | None = None):
        if swing not in ("l_sole", "r_sole"):
            raise ValueError(f"swing: expected 'l_sole' or 'r_sole', got {swing!r}")
        if phase not in ("swing", "shift"):
            raise ValueError(f"phase: expected 'swing' or 'shift', got {phase!r}")
        robot = load_robot("nao")
        self.swing, self.stance, self.phase = swing, other_sole(swing), phase
        self.terms = _Terms(robot, self.stance, swing)
        leg = "left" if swing == "l_sole" else "right"
        name = name or f"nao_walk_{leg}" + ("" if phase == "swing" else "_shift")
        if phase == "swing":
            def cost(q):
                return sum(self.terms.squares(q, pelvis=True, com=False).values())
            task = self.terms.swing_position
        else:
            def cost(q):
                return sum(self.terms.squares(q, pelvis=False, com=False).values())

            def task(q):
                return torch.cat([self.terms.swing_position(q), self.terms.pelvis(q)], -1)
        super().__init__(robot, cost=cost, sampler=self._sample, task=task, name=name,
                         version="1", oracle=NAO_ORACLE,
                         initial=torch.tensor([HOME], dtype=torch.float64))

    def _sample(self, n: int, generator=None) -> torch.Tensor:
        """n targets: the poses of random steps, (n, m)."""
        plan = step_plans(max(1, -(-n // POINTS_PER_PHASE)), self.swing, generator, self.robot)
        pts = plan.swing if self.phase == "swing" else plan.shift
        return pts.reshape(-1, pts.shape[-1])[:n]

    def phase_skill(self, phase: str) -> "NaoWalk":
        """The same leg's skill of the given phase."""
        return self if phase == self.phase else NaoWalk(self.swing, phase)

    def stable(self, q: torch.Tensor, margin: float = STABILITY_MARGIN) -> torch.Tensor:
        """(B,) statically stable: single support (swing) or double support (shift)."""
        q = check_matrix("q", q, cols=self.dim)
        return static_stability(self.robot, q, margin, self.stance, self.phase == "shift")

    def _steps_key(self, swing: "NaoWalk", shift: "NaoWalk", chunk: int) -> dict:
        """The steps stream's cache key: both phases' costs and task maps, the step sampler."""
        key = swing._key("random", 0, chunk)
        probes = probe_states(self.robot.lower, self.robot.upper)
        plan = step_plans(4, self.swing, probe_generator(), self.robot)
        key.update(kind="steps", seed=None,
                   cost=f"{key['cost']}+{fingerprint_map(shift._cost, probes)}",
                   task=f"{key['task']}+{fingerprint_map(shift._task, probes)}",
                   targets=digest(plan.swing, plan.shift))
        return key

    def step_rows(self, seed: int, c: int) -> dict:
        """Chunk c of the steps stream ``seed``, computed afresh from
        :func:`~.generate.chunk_generator` (seed, c) alone: S = :data:`STEP_CHUNK` random steps,
        both phases solved.

        Returns:
            dict of start, goal (S, 3), apex (S,), q_swing, q_shift (S, 10, D), cost_swing,
            cost_shift (S, 10), tie and ok (S,) (every pose of both phases solved).
        """
        swing, shift = self.phase_skill("swing"), self.phase_skill("shift")
        t, chunk = POINTS_PER_PHASE, STEP_CHUNK
        gen = chunk_generator(seed, c)
        plan = step_plans(chunk, self.swing, gen, self.robot)
        sw = swing.solve(plan.swing.reshape(-1, 3), generator=gen, warn_ties=False)
        sh = shift.solve(plan.shift.reshape(-1, 5), generator=gen, warn_ties=False)
        good = sw.ok.reshape(chunk, t).all(1) & sh.ok.reshape(chunk, t).all(1)
        return {"start": plan.start, "goal": plan.goal, "apex": plan.apex,
                "q_swing": sw.q.reshape(chunk, t, -1), "q_shift": sh.q.reshape(chunk, t, -1),
                "cost_swing": sw.cost.reshape(chunk, t), "cost_shift": sh.cost.reshape(chunk, t),
                "tie": (sw.tie | sh.tie).reshape(chunk, t).any(1), "ok": good}

    def steps(self, n_steps: int, seed: int = 0, cache_dir=None, progress: bool = False,
              refresh: bool = False, workers: int = 1, engine: str = "local",
              ray_address: str | None = None) -> tuple[StepPlan, SkillData, SkillData]:
        """Solve both phases of ``n_steps`` random steps; steps with a failed pose are replaced.

        The steps come in chunks of :data:`STEP_CHUNK` steps whose draws depend on (seed, chunk)
        only (:mod:`.generate`): ``steps(n)`` is the first n solved steps of one stream, cached
        (``<swing skill name>_steps_seed<seed>.pt``, see :mod:`.cache`) and resumable, with one
        progress bar.

        Args:
            n_steps: S steps; seed: the stream; cache_dir, progress, refresh, workers, engine,
                ray_address: as :meth:`Skill.dataset`.

        Returns:
            (plan (S steps), swing data (S·10 poses), shift data (S·10 poses)); each SkillData's
            ``traj`` is the step index, points in phase order.
        """
        if not isinstance(n_steps, int) or isinstance(n_steps, bool) or n_steps < 1:
            raise ValueError(f"n_steps: expected a positive integer, got {n_steps!r}")
        swing, shift = self.phase_skill("swing"), self.phase_skill("shift")
        t, chunk = POINTS_PER_PHASE, STEP_CHUNK
        files = None
        if self.cache and cache_dir is not False:
            files = StreamFiles(f"{swing.name}_steps_seed{seed}",
                                {**self._steps_key(swing, shift, chunk), "seed": int(seed)},
                                cache_dir)
        rows, made = run_stream(lambda c: self.step_rows(seed, c), files=files, need=n_steps,
                                refresh=refresh, progress=progress, unit="step",
                                desc=f"oracle {swing.name} steps", what="random steps",
                                workers=workers, engine=engine, ray_address=ray_address)
        idx = rows["ok"].nonzero().squeeze(-1)[:n_steps]
        tried = int(idx[-1]) + 1
        plan = plan_of(rows["start"][idx], rows["goal"][idx], rows["apex"][idx], self.swing,
                       self.robot)
        traj = torch.arange(n_steps).repeat_interleave(t)
        ties = int(rows["tie"][idx].sum())
        if made and ties:
            warnings.warn(f"{swing.name}: {ties} of {n_steps} steps have a pose with two distinct "
                          f"optima of nearly equal cost", stacklevel=2)
        meta = {"kind": "steps", "n_steps": n_steps, "seed": seed, "success_rate": n_steps / tried,
                "ties": ties, "chunk": chunk}
        sw = swing.with_limits(SkillData(
            q=rows["q_swing"][idx].reshape(-1, self.dim), x=plan.swing.reshape(-1, 3), traj=traj,
            cost=rows["cost_swing"][idx].reshape(-1), skill=swing.name,
            meta={**meta, "phase": "swing"}))
        sh = shift.with_limits(SkillData(
            q=rows["q_shift"][idx].reshape(-1, self.dim), x=plan.shift.reshape(-1, 5),
            traj=traj.clone(), cost=rows["cost_shift"][idx].reshape(-1), skill=shift.name,
            meta={**meta, "phase": "shift"}))
        return plan, sw, sh

    def dataset(self, n: int = 100, seed: int = 0, cache_dir=None, progress: bool = True,
                refresh: bool = False, workers: int = 1, engine: str = "local",
                ray_address: str | None = None) -> SkillData:
        """n poses of this phase from ⌈n / 10⌉ random steps (trajectory id = step); the first
        steps of the :meth:`steps` stream."""
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ValueError(f"n: expected a positive integer, got {n!r}")
        _, sw, sh = self.steps(-(-n // POINTS_PER_PHASE), seed, cache_dir, progress, refresh,
                               workers, engine, ray_address)
        data = sw if self.phase == "swing" else sh
        return self.with_limits(data.subset(torch.arange(n)))


def nao_walk_left() -> NaoWalk:
    """§VII-A: steps of the left foot over the right stance foot (swing phase; see
    :meth:`NaoWalk.phase_skill` for the weight shift)."""
    return NaoWalk("l_sole", "swing")


def nao_walk_right() -> NaoWalk:
    """§VII-A: steps of the right foot over the left stance foot (swing phase)."""
    return NaoWalk("r_sole", "swing")


# ---------------------------------------------------------------------------- balance
class NaoBalance(Skill):
    """§VII-C: stand on the left foot and hold the right foot at a target (m = 3).

    ``solve`` marks as failed (``ok`` False) the poses whose task terms (flat + upright + com)
    exceed ``MAX_BALANCE_COST`` or that are not statically stable, so that datasets hold good
    poses only. Its posture term pulls towards ``balance_starts()[0]`` with weight
    :data:`W_POSTURE_BALANCE`.
    """

    def __init__(self, max_cost: float = MAX_BALANCE_COST, margin: float = STABILITY_MARGIN):
        robot = load_robot("nao")
        self.stance, self.swing = "l_sole", "r_sole"
        self.terms = _Terms(robot, self.stance, self.swing, posture=W_POSTURE_BALANCE)
        self.terms.home = balance_starts()[0]
        self.max_cost, self.margin = float(max_cost), float(margin)

        def cost(q):
            return sum(self.terms.squares(q, pelvis=False, com=True).values())

        super().__init__(robot, cost=cost, sampler=balance_sampler, task=self.terms.swing_position,
                         name="nao_balance", version="4", oracle=NAO_ORACLE,
                         initial=balance_starts())

    def _settings(self) -> dict:
        return {"max_cost": self.max_cost, "margin": self.margin}

    def stable(self, q: torch.Tensor, margin: float | None = None) -> torch.Tensor:
        """(B,) statically stable on the left foot."""
        q = check_matrix("q", q, cols=self.dim)
        return static_stability(self.robot, q, self.margin if margin is None else margin,
                                self.stance)

    def solve(self, x, generator=None, settings=None, warn_ties: bool = True,
              discard: bool = True, **search) -> OracleSolution:
        """The oracle (:meth:`Skill.solve`, ``search`` its search and audit); with ``discard``
        (default) costly or unstable poses count as failures too (``ok`` False), as in the
        datasets."""
        sol = super().solve(x, generator=generator, settings=settings, warn_ties=warn_ties,
                            **search)
        if not discard:
            return sol
        q = torch.where(sol.ok[:, None], sol.q, torch.zeros_like(sol.q))
        with torch.no_grad():
            terms = self.terms.squares(q, pelvis=False, com=True)
            task_cost = terms["flat"] + terms["upright"] + terms["com"]
            good = (task_cost <= self.max_cost) & self.stable(q)
        sol.ok = sol.ok & good
        return sol


def balance_starts() -> torch.Tensor:
    """(2, J) the balance oracle's initial poses (see :data:`BALANCE_ROLL`)."""
    a = torch.tensor(HOME, dtype=torch.float64)
    r = BALANCE_ROLL
    a[1], a[5], a[6], a[10] = -r, r, -r, r          # L/R HipRoll −r, L/R AnkleRoll +r
    b = a.clone()
    b[7], b[8], b[9] = -2 * KNEE_BEND, 4 * KNEE_BEND, -2 * KNEE_BEND
    return torch.stack([a, b])


def balance_sampler(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Uniform swing foot targets in Eq. 24's box (m, relative to the stance sole): (n, 3)."""
    lo = torch.tensor([b[0] for b in BALANCE_BOX], dtype=torch.float64)
    hi = torch.tensor([b[1] for b in BALANCE_BOX], dtype=torch.float64)
    return lo + torch.rand(n, 3, generator=generator, dtype=torch.float64) * (hi - lo)


def nao_balance() -> NaoBalance:
    """§VII-C: balance on the left foot with the right foot at a target."""
    return NaoBalance()
