"""A 3-D pick-and-place demonstration set mirroring the paper's iCub data (§VIII-B, Fig. 28):
``tm.load_skill("pick_place")``.

The iCub recordings are not shipped, so the project makes its own: 5 demonstrations of 100
samples each, from starts scattered around x_start = [1.8, 1.8, −1.1] to the goal at the origin,
lifting over an intermediate region. Demonstration i, at phase s ∈ [0, 1],

    p_i(s) = (1 − s) x_start,i + h_i sin(π s) e_z + w_i sin(π s) n + c_i sin(2π s) (1 − s) e_z,

with x_start,i = x_start + N(0, σ_start² I) (σ_start = 0.05), a lift h_i ~ U(0.6, 0.8) above the
straight line, a sideways bow w_i ~ U(−0.12, 0.12) along n, the horizontal unit vector normal to
the start's direction, and a small asymmetry c_i ~ U(0, 0.1) so that the rise is steeper than
the descent. The phase follows the minimum-jerk law s(t) = 10τ³ − 15τ⁴ + 6τ⁵ over 100 samples
evenly spaced in time τ ∈ [0, 1] (a 2 s motion, dt = 2/99 s), so the samples slow down at both
ends like a recorded reach. Seeded (seed 0 by default): the same set every time.
"""
from __future__ import annotations

import math

import numpy as np

from .demonstrations import DemonstrationSkill

START = np.array([1.8, 1.8, -1.1])
DEMONSTRATIONS = 5
SAMPLES = 100
DURATION = 2.0


def make_demonstrations(num: int = DEMONSTRATIONS, samples: int = SAMPLES,
                        seed: int = 0) -> np.ndarray:
    """The generator of the module docstring: (S, N, 3) demonstrations ending at the origin."""
    if not isinstance(num, int) or num < 1:
        raise ValueError(f"num: expected a positive integer, got {num!r}")
    if not isinstance(samples, int) or samples < 2:
        raise ValueError(f"samples: expected an integer >= 2, got {samples!r}")
    rng = np.random.default_rng(seed)
    tau = np.linspace(0.0, 1.0, samples)
    s = (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5)[:, None]           # (N, 1)
    ez = np.array([0.0, 0.0, 1.0])
    normal = np.array([-START[1], START[0], 0.0]) / math.hypot(START[0], START[1])
    demos = []
    for _ in range(num):
        start = START + rng.normal(0.0, 0.05, 3)
        lift, bow, skew = rng.uniform(0.6, 0.8), rng.uniform(-0.12, 0.12), rng.uniform(0.0, 0.1)
        bump = np.sin(np.pi * s)
        p = ((1 - s) * start + lift * bump * ez + bow * bump * normal
             + skew * np.sin(2 * np.pi * s) * (1 - s) * ez)
        p[-1] = 0.0                                                      # exactly at the goal
        demos.append(p)
    return np.stack(demos)


def pick_place(seed: int = 0) -> DemonstrationSkill:
    """The pick_place skill: demonstrations (5, 100, 3)."""
    return DemonstrationSkill(make_demonstrations(seed=seed), name="pick_place",
                              dt=DURATION / (SAMPLES - 1),
                              meta={"source": "torchmanifold.skills.pick_place generator",
                                    "seed": seed})
