"""The start/goal queries of ``plan.py`` (``cfg.queries``): checked against the skill, then built
as joint states — random oracle solutions, task-space targets solved by the oracle, or explicit
joint states (``queries.mode``)."""
from __future__ import annotations

import dataclasses
import logging
import math

import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from .schema import PipelineConfigError

log = logging.getLogger(__name__)

__all__ = ["QuerySpec", "query_spec", "build_queries", "random_queries", "matrix"]


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def matrix(key: str, value, cols: int, what: str) -> torch.Tensor:
    """A config list of ``cols`` numbers, or a list of such lists, as a (B, cols) float64 tensor."""
    expected = (f"a list of {cols} numbers ({what}) or a list of such lists")
    if isinstance(value, ListConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if value is None:
        raise PipelineConfigError(f"{key}: required by this queries.mode; expected {expected}")
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise PipelineConfigError(f"{key}: expected {expected}, got {value!r}")
    rows = value if isinstance(value[0], (list, tuple)) else [value]
    for i, row in enumerate(rows):
        if (not isinstance(row, (list, tuple)) or len(row) != cols
                or not all(_is_number(v) for v in row)):
            where = f"{key}[{i}]" if rows is value else key
            raise PipelineConfigError(f"{where}: expected {cols} numbers ({what}), got {row!r}")
        if not all(math.isfinite(v) for v in row):
            where = f"{key}[{i}]" if rows is value else key
            raise PipelineConfigError(f"{where}: expected finite numbers, got {row!r}")
    return torch.tensor(rows, dtype=torch.float64)


@dataclasses.dataclass(frozen=True)
class QuerySpec:
    """The checked ``cfg.queries``.

    Attributes:
        mode: ``random``, ``targets`` or ``states``.
        n: queries (random).
        seed: seed of the targets and the oracle's starts.
        start, goal: (B, m) targets or (B, D) states (targets / states), else None.
    """

    mode: str
    n: int
    seed: int
    start: torch.Tensor | None
    goal: torch.Tensor | None


def query_spec(cfg: DictConfig, skill) -> QuerySpec:
    """Check ``cfg.queries`` against the skill (task dimension m, state dimension D, limits); the
    mode, n and seed were checked with the config (:class:`.schema.QueriesConfig`).

    Raises:
        PipelineConfigError: a missing or malformed start/goal, start/goal of different lengths,
            states outside the joint limits.
    """
    q = cfg.queries
    mode, n, seed, start, goal = q.mode, int(q.n), int(q.seed), q.start, q.goal
    if mode == "random":
        return QuerySpec(mode, n, seed, None, None)
    if mode == "targets":
        what = f"a task-space target of skill {skill.name}, m={skill.task_dim}"
        start = matrix("queries.start", start, skill.task_dim, what)
        goal = matrix("queries.goal", goal, skill.task_dim, what)
    else:
        what = f"a joint state of robot {skill.robot.name}, D={skill.dim}"
        start = matrix("queries.start", start, skill.dim, what)
        goal = matrix("queries.goal", goal, skill.dim, what)
        lower, upper = skill.robot.lower.double(), skill.robot.upper.double()
        for key, states in (("queries.start", start), ("queries.goal", goal)):
            bad = (states < lower) | (states > upper)
            if bool(bad.any()):
                i, j = (int(v) for v in bad.nonzero()[0])
                names = list(getattr(skill.robot, "joint_names", []) or [])
                joint = names[j] if len(names) == skill.dim else f"q{j + 1}"
                raise PipelineConfigError(
                    f"{key}[{i}]: {joint} = {float(states[i, j]):.4g} is outside the joint "
                    f"limits [{float(lower[j]):.4g}, {float(upper[j]):.4g}] of robot "
                    f"{skill.robot.name} (states are in radians)")
    if start.shape[0] != goal.shape[0]:
        raise PipelineConfigError(f"queries.goal: expected as many entries as queries.start "
                                  f"({start.shape[0]}), got {goal.shape[0]}")
    return QuerySpec(mode, start.shape[0], seed, start, goal)


def _solve_targets(skill, key: str, targets: torch.Tensor, generator) -> torch.Tensor:
    """Oracle states of the (B, m) targets; any unreachable one is an error naming it."""
    sol = skill.solve(targets, generator=generator, warn_ties=False)
    if not bool(sol.ok.all()):
        i = int((~sol.ok).nonzero()[0])
        bad = int((~sol.ok).sum())
        raise PipelineConfigError(
            f"{key}[{i}] = {[round(float(v), 6) for v in targets[i]]}: the oracle of skill "
            f"{skill.name} cannot reach this target (residual {float(sol.residual[i]):.2e}; "
            f"{bad} of {len(targets)} unreachable). Choose targets in the skill's workspace")
    if bool(sol.tie.any()):
        log.warning("%s: %d targets have two optima of nearly equal cost; the oracle picked one",
                    key, int(sol.tie.sum()))
    return sol.q


def random_queries(skill, n: int, seed: int) -> dict:
    """n start/goal pairs of oracle solutions for targets drawn by the skill's sampler.

    Targets the oracle cannot solve, or whose optimum ties with another, are dropped and
    replaced; the first n solutions are the starts, the next n the goals.

    Returns:
        dict with ``start``, ``goal`` (n, D) states and ``start_target``, ``goal_target`` (n, m),
        the same for the same seed.
    """
    gen = torch.Generator().manual_seed(seed)
    xs, qs, have, tried = [], [], 0, 0
    while have < 2 * n:
        if tried > 20 * 2 * n:
            raise PipelineConfigError(
                f"queries.mode=random: the oracle solved only {have} of {tried} targets drawn "
                f"by skill {skill.name}'s sampler; {2 * n} are needed")
        want = max(8, math.ceil(1.3 * (2 * n - have)))
        x = skill.sample(want, gen)
        sol = skill.solve(x, generator=gen, warn_ties=False)
        keep = sol.ok & ~sol.tie
        xs.append(x[keep])
        qs.append(sol.q[keep])
        have += int(keep.sum())
        tried += len(x)
    x, q = torch.cat(xs), torch.cat(qs)
    return {"start": q[:n], "goal": q[n:2 * n], "start_target": x[:n],
            "goal_target": x[n:2 * n]}


def build_queries(skill, spec: QuerySpec) -> dict:
    """Start/goal states (and targets) of the queries.

    Returns:
        dict with ``start``, ``goal`` (B, D) float64 states and, for modes random and targets,
        ``start_target``, ``goal_target`` (B, m).
    """
    if spec.mode == "random":
        return random_queries(skill, spec.n, spec.seed)
    if spec.mode == "targets":
        gen = torch.Generator().manual_seed(spec.seed)
        return {"start": _solve_targets(skill, "queries.start", spec.start, gen),
                "goal": _solve_targets(skill, "queries.goal", spec.goal, gen),
                "start_target": spec.start, "goal_target": spec.goal}
    return {"start": spec.start, "goal": spec.goal}
