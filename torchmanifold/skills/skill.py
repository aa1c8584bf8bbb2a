"""A skill: a robot, a task cost J(q), a sampler of task-space targets, and the oracle.

The oracle resolves the robot's redundancy for each target, ``min J(q) s.t. f(q) = x`` within the
joint limits; its solutions are the example states the manifold is learnt from (§IV-A1). Datasets
are cached under ``data/`` keyed by skill, size and seed, and regenerated when missing or stale.
"""
from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import torch

from .._files import atomic_file

from .._checks import check_matrix
from .oracle import OracleSettings, OracleSolution, solve_batch

DATA_VERSION = 1


def default_data_dir() -> Path:
    """Where datasets are cached: ``$TORCHMANIFOLD_DATA`` or ``./data``."""
    return Path(os.environ.get("TORCHMANIFOLD_DATA", "data"))


@dataclass
class SkillData:
    """Example solutions of a skill.

    Attributes:
        q: (N, D) states (joint positions), float64.
        x: (N, m) task points of the states.
        traj: (N,) int64 trajectory ids (one id per point for pointwise data, so no temporal
            links are added to the neighbourhood graph).
        cost: (N,) the task cost of each state.
        skill: name of the skill.
        meta: plain settings used to make the data.
    """

    q: torch.Tensor
    x: torch.Tensor
    traj: torch.Tensor
    cost: torch.Tensor
    skill: str = "custom"
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return self.q.shape[0]

    def subset(self, index: torch.Tensor) -> "SkillData":
        """The points at ``index`` (N',) as a new SkillData."""
        return replace(self, q=self.q[index], x=self.x[index], traj=self.traj[index],
                       cost=self.cost[index])


def _save_atomic(obj, path: Path) -> None:
    with atomic_file(path) as fh:
        torch.save(obj, fh)


class Skill:
    """A robot task whose optimal solutions form a skill manifold.

    Args:
        robot: a :class:`torchmanifold.Robot`.
        cost: J, (B, D) -> (B,), differentiable twice (the oracle uses its Hessian).
        sampler: ``sampler(n, generator) -> (n, m)`` task-space targets.
        task: f, (B, D) -> (B, m) task map; defaults to the tip position ``robot.position``.
        name: skill name, used in cache file names.
        version: bump it when the cost, task or sampler changes, so cached data goes stale.
        oracle: oracle settings (starts, tolerances).
        initial: optional (S0, D) starts the oracle tries for every target besides random ones.
        pool: optional (P, m) fixed target set (a grid): datasets are subsets of its solutions.
        cache: whether :meth:`dataset` caches to disk.
        spec: the plain config dict the skill was built from (:mod:`.config`), or None; the
            dataset cache keys on it, so two configs that differ make different files.
    """

    def __init__(self, robot, cost: Callable, sampler: Callable | None = None, *,
                 task: Callable | None = None, name: str = "custom", version: str = "1",
                 oracle: OracleSettings = OracleSettings(), initial: torch.Tensor | None = None,
                 pool: torch.Tensor | None = None, cache: bool = True, spec: dict | None = None):
        if not callable(cost):
            raise ValueError("cost: expected a callable (B, D) -> (B,)")
        if sampler is None and pool is None:
            raise ValueError("sampler: expected a callable sampler(n, generator) -> (n, m), "
                             "or a fixed target pool")
        if sampler is not None and not callable(sampler):
            raise ValueError("sampler: expected a callable sampler(n, generator) -> (n, m)")
        self.robot = robot
        self._cost = cost
        self._sampler = sampler
        self._task = task if task is not None else robot.position
        self.name = name
        self.version = str(version)
        self.oracle = oracle
        self.initial = None if initial is None else check_matrix("initial", initial, cols=robot.dof)
        self.pool = None if pool is None else check_matrix("pool", pool)
        self.cache = cache
        self.spec = None if spec is None else json.loads(json.dumps(spec, sort_keys=True))
        probe = self._task(torch.zeros(1, robot.dof, dtype=torch.float64))
        self.task_dim = probe.shape[-1]

    # ------------------------------------------------------------------ maps
    @property
    def dim(self) -> int:
        """D, the state dimension (the robot's degrees of freedom)."""
        return self.robot.dof

    def _check_q(self, q) -> torch.Tensor:
        return check_matrix("q", q, cols=self.dim)

    def cost(self, q) -> torch.Tensor:
        """The task's true cost. q: (B, D) -> (B,)."""
        return self._cost(self._check_q(q))

    def task(self, q) -> torch.Tensor:
        """Task point of each state. q: (B, D) -> (B, m)."""
        return self._task(self._check_q(q))

    def sample(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n task-space targets: (n, m), float64."""
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n: expected a positive integer, got {n!r}")
        if self._sampler is None:
            idx = torch.randperm(len(self.pool), generator=generator)[:n]
            return self.pool[idx]
        return torch.as_tensor(self._sampler(n, generator), dtype=torch.float64)

    # ------------------------------------------------------------------ oracle
    def solve(self, x, generator: torch.Generator | None = None,
              settings: OracleSettings | None = None, warn_ties: bool = True) -> OracleSolution:
        """The oracle: the global minimiser of J subject to f(q) = x for each target.

        Args:
            x: (B, m) task-space targets.
            generator: for the random starts.
            settings: oracle settings (default: the skill's).
            warn_ties: warn when some targets have two nearly equal optima.

        Returns:
            OracleSolution with q (B, D), ok (B,), cost, residual, tie flags.
        """
        x = check_matrix("x", x, cols=self.task_dim, dtype=torch.float64)
        settings = settings or self.oracle
        lower, upper = self.robot.lower.double(), self.robot.upper.double()
        sol = solve_batch(x, self._cost, self._task, lower, upper, settings,
                          initial=self.initial, generator=generator)
        if warn_ties and bool(sol.tie.any()):
            warnings.warn(f"{self.name}: {int(sol.tie.sum())} of {len(x)} targets have two distinct "
                          f"optima of nearly equal cost; the solution set splits into sheets there "
                          f"and is not one smooth manifold (see sol.tie)", stacklevel=2)
        return sol

    def solve_many(self, x: torch.Tensor, generator: torch.Generator | None = None,
                   chunk: int = 64, progress: bool = False) -> OracleSolution:
        """:meth:`solve` in chunks of targets, with an optional progress bar."""
        x = check_matrix("x", x, cols=self.task_dim, dtype=torch.float64)
        parts = []
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(x), desc=f"oracle {self.name}", unit="target")
        for i in range(0, len(x), chunk):
            parts.append(self.solve(x[i:i + chunk], generator=generator, warn_ties=False))
            if bar is not None:
                bar.update(len(parts[-1].ok))
        if bar is not None:
            bar.close()
        merged = OracleSolution.concat(parts)
        if bool(merged.tie.any()):
            warnings.warn(f"{self.name}: {int(merged.tie.sum())} of {len(x)} targets have two "
                          f"distinct optima of nearly equal cost; the data is not one smooth "
                          f"manifold there (see sol.tie)", stacklevel=2)
        return merged

    # ------------------------------------------------------------------ data
    def _key(self, kind: str, n: int, seed: int) -> dict:
        key = {"skill": self.name, "version": self.version, "data_version": DATA_VERSION,
               "kind": kind, "n": n, "seed": seed, "robot": self.robot.name,
               "oracle": asdict(self.oracle)}
        if self.spec is not None:
            key["spec"] = self.spec
            key["robot_fingerprint"] = self.robot.fingerprint()
        return key

    def _cache_path(self, key: dict, cache_dir: Path) -> Path:
        digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:8]
        return cache_dir / f"{self.name}_{key['kind']}_n{key['n']}_seed{key['seed']}_{digest}.pt"

    def _cached(self, key: dict, make: Callable[[], SkillData], cache_dir) -> SkillData:
        if not self.cache or cache_dir is False:
            return make()
        path = self._cache_path(key, Path(cache_dir) if cache_dir else default_data_dir())
        if path.is_file():
            try:
                blob = torch.load(path, weights_only=True)
                if blob.get("key") == key:
                    return SkillData(**blob["data"])
            except Exception:  # unreadable or older format: regenerate below
                pass
        data = make()
        _save_atomic({"key": key, "data": {f: getattr(data, f) for f in
                                           SkillData.__dataclass_fields__}}, path)
        return data

    def _from_solution(self, x: torch.Tensor, sol: OracleSolution, meta: dict) -> SkillData:
        ok = sol.ok
        q = sol.q[ok]
        return SkillData(q=q, x=x[ok], traj=torch.arange(q.shape[0]), cost=sol.cost[ok],
                         skill=self.name, meta=meta)

    def pool_dataset(self, cache_dir=None, progress: bool = True) -> SkillData:
        """The oracle's solutions for the whole target pool (failures discarded)."""
        if self.pool is None:
            raise ValueError(f"{self.name}: this skill has no fixed target pool")
        key = self._key("pool", len(self.pool), 0)

        def make():
            gen = torch.Generator().manual_seed(0)
            sol = self.solve_many(self.pool, generator=gen, progress=progress)
            return self._from_solution(self.pool, sol, {"kind": "pool",
                                                        "success_rate": float(sol.ok.double().mean()),
                                                        "ties": int(sol.tie.sum())})
        return self._cached(key, make, cache_dir)

    def dataset(self, n: int = 100, seed: int = 0, cache_dir=None,
                progress: bool = True) -> SkillData:
        """n example solutions: random targets solved by the oracle, failures discarded and
        replaced, or n points of the pool's solutions (a random subsample, as in §V-A1).

        Args:
            n: number of points.
            seed: seed of the targets and of the oracle's starts.
            cache_dir: cache folder (default ``data/``), or False to skip the cache.
            progress: show a progress bar while the oracle works.

        Returns:
            SkillData with N = n points.
        """
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n: expected a positive integer, got {n!r}")
        if self.pool is not None:
            full = self.pool_dataset(cache_dir=cache_dir, progress=progress)
            if n > len(full):
                raise ValueError(f"n: the {self.name} pool has {len(full)} solved targets, "
                                 f"asked for {n}")
            idx = torch.randperm(len(full), generator=torch.Generator().manual_seed(seed))[:n]
            data = full.subset(idx)
            data.traj = torch.arange(n)
            data.meta = {**full.meta, "kind": "subsample", "n": n, "seed": seed}
            return data
        key = self._key("random", n, seed)

        def make():
            gen = torch.Generator().manual_seed(seed)
            xs, sols, total, tried = [], [], 0, 0
            while total < n:
                if tried > 20 * n:
                    raise ValueError(f"{self.name}: the oracle solved only {total} of {tried} "
                                     f"sampled targets; the sampler draws unreachable targets")
                want = max(8, int(1.3 * (n - total)))
                x = self.sample(want, gen)
                sol = self.solve_many(x, generator=gen, progress=progress)
                xs.append(x)
                sols.append(sol)
                total += int(sol.ok.sum())
                tried += want
            x = torch.cat(xs)
            sol = OracleSolution.concat(sols)
            data = self._from_solution(x, sol, {"kind": "random", "n": n, "seed": seed,
                                                "success_rate": total / tried,
                                                "ties": int(sol.tie.sum())})
            keep = torch.arange(n)
            data = data.subset(keep)
            data.traj = keep
            return data
        return self._cached(key, make, cache_dir)

    def __repr__(self) -> str:
        return f"Skill(name={self.name!r}, robot={self.robot.name!r}, D={self.dim}, m={self.task_dim})"
