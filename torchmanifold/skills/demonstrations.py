"""Skills given by demonstrations rather than by an oracle (§VIII).

A demonstration skill is a small set of S recorded motions, each N_s samples of a position in
task space; the position itself is the state (D = m = 2 for LASA, 3 for pick_place), so there is
no robot and no oracle. Its :meth:`DemonstrationSkill.dataset` is a :class:`SkillData` whose
trajectory ids make the neighbourhood graph link consecutive samples of one demonstration
(§VIII-C), so ``tm.fit_manifold(skill.dataset(), d=1, num_kernels=5)`` learns the paper's model.
"""
from __future__ import annotations

import torch

from .._checks import as_float_tensor, check_finite
from .._paths import resample_path
from .skill import SkillData


class DemonstrationSkill:
    """A skill learnt from demonstrated motions (LASA shapes, pick_place).

    Args:
        demonstrations: (S, N, D) S demonstrations of N samples each (positions).
        name: skill name.
        dt: sampling period of the demonstrations (seconds), for the baselines' time limits.
        meta: how the demonstrations were made (source, generator settings).

    Attributes:
        demonstrations: (S, N, D) float64.
        dt: sampling period.
        name: skill name.

    Raises:
        ValueError: ``demonstrations`` not a finite float (S, N, D) array with S >= 1, N >= 2,
            D >= 2 (integer tensors are rejected), or ``dt`` not positive.
    """

    def __init__(self, demonstrations, name: str = "demonstrations", dt: float = 0.01,
                 meta: dict | None = None):
        demos = as_float_tensor("demonstrations", demonstrations, dtype=torch.float64)
        if demos.dim() != 3 or demos.shape[0] < 1 or demos.shape[1] < 2 or demos.shape[2] < 2:
            raise ValueError(f"demonstrations: expected shape (S, N, D) with S >= 1, N >= 2, "
                             f"D >= 2, got {tuple(demos.shape)}")
        check_finite("demonstrations", demos)
        if not dt > 0:
            raise ValueError(f"dt: expected a positive sampling period, got {dt!r}")
        self.demonstrations = demos
        self.name = name
        self.dt = float(dt)
        self.meta = dict(meta or {})

    # ------------------------------------------------------------------ geometry
    @property
    def dim(self) -> int:
        """D, the state (= task) dimension."""
        return self.demonstrations.shape[-1]

    @property
    def task_dim(self) -> int:
        """m = D: the state is the task-space position."""
        return self.dim

    @property
    def num_demonstrations(self) -> int:
        return self.demonstrations.shape[0]

    @property
    def starts(self) -> torch.Tensor:
        """(S, D) the first sample of each demonstration."""
        return self.demonstrations[:, 0]

    @property
    def goal(self) -> torch.Tensor:
        """(D,) the demonstrations' mean end point (the attractor)."""
        return self.demonstrations[:, -1].mean(0)

    @property
    def extent(self) -> float:
        """The largest side of the demonstrations' bounding box: the length scale that
        perturbations, tolerances and shape scores are measured in."""
        flat = self.demonstrations.reshape(-1, self.dim)
        return float((flat.max(0).values - flat.min(0).values).max())

    def task(self, q) -> torch.Tensor:
        """The identity task map: (B, D) -> (B, D)."""
        return as_float_tensor("q", q)

    # ------------------------------------------------------------------ data
    def resampled(self, per_demo: int | None = None) -> torch.Tensor:
        """(S, N', D): each demonstration resampled to N' points evenly spaced by arc length
        (the recorded samples when per_demo is None)."""
        if per_demo is None:
            return self.demonstrations.clone()
        if not isinstance(per_demo, int) or per_demo < 2:
            raise ValueError(f"per_demo: expected an integer >= 2, got {per_demo!r}")
        # evenly by arc length: recorded motions slow down near the goal, so samples evenly
        # spaced in time crowd there, and the graph wants evenly spaced neighbours
        return resample_path(self.demonstrations, per_demo)

    def speeds(self, per_demo: int | None = None) -> torch.Tensor:
        """(S·N',) the demonstrated speed (data units per second, from central differences of
        the recorded samples every ``dt``) at the points of :meth:`dataset` with the same
        ``per_demo``, in their order — the time law of
        :class:`~torchmanifold.planning.demonstration.DemonstrationPlanner` (``speed=``)."""
        demos = self.demonstrations
        s, n, _ = demos.shape
        speed = torch.gradient(demos, spacing=self.dt, dim=1)[0].norm(dim=-1)       # (S, N)
        if per_demo is None:
            return speed.reshape(-1)
        if not isinstance(per_demo, int) or per_demo < 2:
            raise ValueError(f"per_demo: expected an integer >= 2, got {per_demo!r}")
        seg = (demos[:, 1:] - demos[:, :-1]).norm(dim=-1)
        cum = torch.cat([seg.new_zeros(s, 1), seg.cumsum(1)], 1)                     # (S, N)
        at = cum[:, -1:] * torch.linspace(0.0, 1.0, per_demo, dtype=cum.dtype)       # (S, N')
        idx = torch.searchsorted(cum.contiguous(), at.contiguous()).clamp(1, n - 1)
        lo, hi = cum.gather(1, idx - 1), cum.gather(1, idx)
        w = ((at - lo) / (hi - lo).clamp_min(torch.finfo(cum.dtype).tiny)).clamp(0.0, 1.0)
        out = speed.gather(1, idx - 1) * (1 - w) + speed.gather(1, idx) * w
        return out.reshape(-1)

    def dataset(self, n: int | None = None, seed: int = 0, *, per_demo: int | None = None,
                **_ignored) -> SkillData:
        """The demonstrations as training data, one trajectory id per demonstration.

        Args:
            n: total points wanted (split evenly: n // S per demonstration), or None.
            seed: unused (the resampling is deterministic); accepted like :meth:`Skill.dataset`.
            per_demo: points per demonstration (instead of n); None with n None: every sample.

        Returns:
            SkillData with q = x the (S·N', D) positions, traj (S·N',) the demonstration index,
            cost zeros.
        """
        if n is not None and per_demo is not None:
            raise ValueError("n: give n (total points) or per_demo, not both")
        if n is not None:
            if not isinstance(n, int) or n < 2 * self.num_demonstrations:
                raise ValueError(f"n: expected an integer >= {2 * self.num_demonstrations} "
                                 f"(2 per demonstration), got {n!r}")
            per_demo = n // self.num_demonstrations
        demos = self.resampled(per_demo)
        s, t, d = demos.shape
        q = demos.reshape(s * t, d)
        traj = torch.arange(s).repeat_interleave(t)
        return SkillData(q=q, x=q.clone(), traj=traj, cost=torch.zeros(s * t, dtype=q.dtype),
                         skill=self.name, meta={**self.meta, "kind": "demonstrations",
                                                "per_demo": t, "demonstrations": s})

    def __repr__(self) -> str:
        s, n, d = self.demonstrations.shape
        return f"DemonstrationSkill(name={self.name!r}, demonstrations={s}, samples={n}, D={d})"
