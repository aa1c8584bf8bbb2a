"""A skill: a robot, a task cost J(q), a sampler of task-space targets, and the oracle.

The oracle resolves the robot's redundancy for each target, ``min J(q) s.t. f(q) = x`` within the
joint limits; its solutions are the example states the manifold is learnt from (§IV-A1).
Datasets are generated in resumable chunks (:mod:`.generate`) and cached in files keyed by
everything that changes them (:mod:`.cache`): a file made with another cost, robot or sampler is
refused with an error that says what differs, never returned.
"""
from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import torch

from .._checks import check_matrix
from .cache import (DATA_FORMAT, PROBES, CacheMismatchError, StreamFiles, default_data_dir,
                    digest, fingerprint_map, probe_generator, probe_states)
from .generate import chunk_generator, run_stream
from .oracle import OracleSolution, solve_batch
from .oracle_settings import OracleSettings

__all__ = ["Skill", "SkillData", "CacheMismatchError", "default_data_dir", "limit_meta",
           "LIMIT_TOL", "CHUNK_SIZE"]

#: targets per chunk of oracle work (part of the cache key: it changes the oracle's batches)
CHUNK_SIZE = 64
#: a state is at a limit when within this distance of it (rad, or m for prismatic joints)
LIMIT_TOL = 1e-6
#: the share of each chunk's targets the audit re-solves with the full search (at least 8)
AUDIT_SHARE = 0.05


def limit_meta(q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor,
               names=None, tol: float = LIMIT_TOL) -> dict:
    """How many states sit at a joint limit.

    Args:
        q: (N, D) states; lower, upper: (D,) limits; names: D joint names.

    Returns:
        ``{"at_limit": states with some joint within tol of a limit, "at_limit_joints":
        {joint name: states at that joint's limit}}`` (only joints with a count > 0).
    """
    lo, hi = lower.to(q), upper.to(q)
    at = ((q - lo).abs() <= tol) | ((hi - q).abs() <= tol)          # (N, D)
    names = list(names) if names is not None else [f"q{i}" for i in range(q.shape[1])]
    counts = at.sum(0).tolist()
    return {"at_limit": int(at.any(1).sum()),
            "at_limit_joints": {nm: int(c) for nm, c in zip(names, counts) if c}}


def _audit_meta(rows: dict, idx: torch.Tensor) -> dict:
    """``{"audited", "audit_cheaper"}``: how many of the stream's rows idx the oracle's audit
    re-solved, and for how many it found a cheaper state (0 and 0 for rows made before it)."""
    if "audited" not in rows:
        return {"audited": 0, "audit_cheaper": 0}
    return {"audited": int(rows["audited"][idx].sum()),
            "audit_cheaper": int(rows["audit_cheaper"][idx].sum())}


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
        meta: plain settings used to make the data; for a robot skill also ``at_limit`` (states
            within 1e-6 of a joint limit), ``at_limit_joints`` (per joint name), ``audited``
            (points the oracle's audit re-solved with the full multi-start search) and
            ``audit_cheaper`` (of those, where it found a cheaper state: 0 unless the adaptive
            search missed a global optimum).
        lower, upper: (D,) float64 joint limits of the robot the data came from, or None
            (demonstration data, raw tensors).
    """

    q: torch.Tensor
    x: torch.Tensor
    traj: torch.Tensor
    cost: torch.Tensor
    skill: str = "custom"
    meta: dict = field(default_factory=dict)
    lower: torch.Tensor | None = None
    upper: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.q.shape[0]

    def subset(self, index: torch.Tensor) -> "SkillData":
        """The points at ``index`` (N',) as a new SkillData (limits and meta kept)."""
        return replace(self, q=self.q[index], x=self.x[index], traj=self.traj[index],
                       cost=self.cost[index])


class Skill:
    """A robot task whose optimal solutions form a skill manifold.

    Args:
        robot: a :class:`torchmanifold.Robot`.
        cost: J, (B, D) -> (B,), differentiable twice (the oracle uses its Hessian).
        sampler: ``sampler(n, generator) -> (n, m)`` task-space targets.
        task: f, (B, D) -> (B, m) task map; defaults to the tip position ``robot.position``.
        name: skill name, used in cache file names (``<name>_<kind>_seed<seed>.pt``).
        version: part of the cache key, for changes that the key cannot see (e.g. a subclass's
            own solve); changes of the cost, task, sampler, robot and oracle settings are
            detected by the key itself.
        oracle: oracle settings (starts, tolerances).
        initial: optional (S0, D) starts the oracle tries for every target besides random ones.
        pool: optional (P, m) fixed target set (a grid): datasets are subsets of its solutions.
        cache: whether :meth:`dataset` caches to disk.
        chunk_size: targets per chunk of oracle work (part of the cache key).
        spec: the plain config dict the skill was built from (:mod:`.config`), or None; kept
            as ``skill.spec`` for inspection (the cache key sees the cost, task and targets it
            describes by evaluating them).

    :meth:`dataset` returns a :class:`SkillData` of float64 (N, J) states within the robot's
    joint limits (D = J).

    Raises:
        ValueError: naming the argument: ``cost`` or ``sampler`` not callable, neither a
            ``sampler`` nor a ``pool``, ``initial`` not a finite (S0, J) matrix, ``pool`` not a
            finite matrix, ``chunk_size`` not a positive integer.
    """

    def __init__(self, robot, cost: Callable, sampler: Callable | None = None, *,
                 task: Callable | None = None, name: str = "custom", version: str = "1",
                 oracle: OracleSettings = OracleSettings(), initial: torch.Tensor | None = None,
                 pool: torch.Tensor | None = None, cache: bool = True,
                 chunk_size: int = CHUNK_SIZE, spec: dict | None = None):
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
        if not isinstance(chunk_size, int) or isinstance(chunk_size, bool) or chunk_size < 1:
            raise ValueError(f"chunk_size: expected a positive integer, got {chunk_size!r}")
        self.chunk_size = chunk_size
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
              settings: OracleSettings | None = None, warn_ties: bool = True,
              search: str = "full", audit: float = 0.0) -> OracleSolution:
        """The oracle: the global minimiser of J subject to f(q) = x for each target.

        Args:
            x: (B, m) task-space targets.
            generator: for the random starts.
            settings: oracle settings (default: the skill's).
            warn_ties: warn when some targets have two nearly equal optima.
            search, audit: as :func:`~.oracle.solve_batch` (the datasets use ``"adaptive"``
                with an audit of :data:`AUDIT_SHARE`).

        Returns:
            OracleSolution with q (B, D), ok (B,), cost, residual, tie flags.
        """
        x = check_matrix("x", x, cols=self.task_dim, dtype=torch.float64)
        settings = settings or self.oracle
        lower, upper = self.robot.lower.double(), self.robot.upper.double()
        sol = solve_batch(x, self._cost, self._task, lower, upper, settings,
                          initial=self.initial, generator=generator, search=search, audit=audit)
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
    def _settings(self) -> dict:
        """Settings of a subclass that change its data beyond cost, task, sampler and oracle
        (e.g. a rule that discards solutions); part of the cache key. Plain JSON values."""
        return {}

    def _key(self, kind: str, seed: int, chunk: int) -> dict:
        """The cache key of a stream (see :mod:`.cache`): everything that changes its data."""
        probes = probe_states(self.robot.lower, self.robot.upper)
        if kind == "pool":
            targets = digest(self.pool)
        else:
            targets = digest(self.sample(PROBES, probe_generator()))
        return {"format": DATA_FORMAT,
                "skill": {"name": self.name, "version": self.version,
                          "class": type(self).__name__, "settings": self._settings()},
                "kind": kind, "robot": self.robot.fingerprint(),
                "task": fingerprint_map(self._task, probes),
                "cost": fingerprint_map(self._cost, probes),
                "targets": targets, "oracle": asdict(self.oracle),
                "initial": digest(self.initial), "seed": int(seed), "chunk": int(chunk)}

    def _files(self, kind: str, seed: int, chunk: int, cache_dir) -> StreamFiles | None:
        if not self.cache or cache_dir is False:
            return None
        return StreamFiles(f"{self.name}_{kind}_seed{seed}", self._key(kind, seed, chunk),
                           cache_dir)

    def _solve_rows(self, x: torch.Tensor, generator: torch.Generator) -> dict:
        """One chunk's rows: targets (R, m), states (R, D), ok, cost, tie, audited,
        audit_cheaper (R,): the adaptive search, audited (:data:`AUDIT_SHARE`)."""
        sol = self.solve(x, generator=generator, warn_ties=False, search="adaptive",
                         audit=AUDIT_SHARE)
        return {"x": x, "q": sol.q, "ok": sol.ok, "cost": sol.cost, "tie": sol.tie,
                "audited": sol.audited, "audit_cheaper": sol.audit_cheaper}

    def chunk_rows(self, kind: str, seed: int, c: int) -> dict:
        """Chunk c of the stream (kind ``"pool"`` or ``"random"``, seed), computed afresh: its
        targets and the oracle's starts come from :func:`~.generate.chunk_generator` (seed, c)
        alone. The pool's stream has seed 0.

        Returns:
            dict of x (R, m), q (R, D), ok, cost, tie (R,), R = :attr:`chunk_size` (or the pool's
            remainder).
        """
        gen = chunk_generator(seed, c)
        if kind == "pool":
            size = self.chunk_size
            return self._solve_rows(self.pool[c * size:(c + 1) * size], gen)
        if kind == "random":
            return self._solve_rows(self.sample(self.chunk_size, gen), gen)
        raise ValueError(f"kind: expected 'pool' or 'random', got {kind!r}")

    def with_limits(self, data: SkillData) -> SkillData:
        """``data`` with this robot's joint limits (``lower``/``upper``, (D,) float64) and the
        count of states at a limit in ``meta`` (see :func:`limit_meta`)."""
        lower, upper = self.robot.lower.double(), self.robot.upper.double()
        data.lower, data.upper = lower, upper
        data.meta = {**data.meta, **limit_meta(data.q, lower, upper, self.robot.joint_names)}
        return data

    def _warn_audit(self, meta: dict) -> None:
        if meta["audit_cheaper"]:
            warnings.warn(f"{self.name}: the audit re-solved {meta['audited']} of the data's "
                          f"targets with the full multi-start search and found a cheaper state "
                          f"for {meta['audit_cheaper']} of them: the adaptive search misses "
                          f"global optima here. Give the oracle more starts (oracle.starts, "
                          f"oracle.neighbour_starts) or initial guesses, and regenerate with "
                          f"refresh=True", stacklevel=3)

    def _warn_ties(self, ties: int, count: int) -> None:
        if ties:
            warnings.warn(f"{self.name}: {ties} of {count} data points have two distinct optima "
                          f"of nearly equal cost; the solution set splits into sheets there and "
                          f"is not one smooth manifold", stacklevel=3)

    def pool_dataset(self, cache_dir=None, progress: bool = True, refresh: bool = False,
                     workers: int = 1, engine: str = "local",
                     ray_address: str | None = None) -> SkillData:
        """The oracle's solutions for the whole target pool (failures discarded).

        Args:
            cache_dir: cache folder (default ``$TORCHMANIFOLD_DATA`` or ``data/``), or False.
            progress: one progress bar while the oracle works.
            refresh: regenerate, replacing a cached file (even one made with another key).
            workers, engine, ray_address: where the chunks are solved, as :meth:`dataset`.

        Returns:
            SkillData of the P' <= P solved pool targets, in pool order.
        """
        if self.pool is None:
            raise ValueError(f"{self.name}: this skill has no fixed target pool")
        size, chunk = len(self.pool), self.chunk_size
        num = -(-size // chunk)

        rows, made = run_stream(lambda c: self.chunk_rows("pool", 0, c),
                                files=self._files("pool", 0, chunk, cache_dir), num_chunks=num,
                                refresh=refresh, progress=progress, total=size,
                                desc=f"oracle {self.name}", what="pool targets", workers=workers,
                                engine=engine, ray_address=ray_address)
        ok = rows["ok"]
        q = rows["q"][ok]
        data = SkillData(q=q, x=rows["x"][ok], traj=torch.arange(q.shape[0]),
                         cost=rows["cost"][ok], skill=self.name,
                         meta={"kind": "pool", "success_rate": float(ok.double().mean()),
                               "ties": int(rows["tie"][ok].sum()), "chunks": num,
                               **_audit_meta(rows, ok.nonzero().squeeze(-1))})
        if made:
            self._warn_ties(data.meta["ties"], len(data))
        self._warn_audit(data.meta)
        return self.with_limits(data)

    def dataset(self, n: int = 100, seed: int = 0, cache_dir=None, progress: bool = True,
                refresh: bool = False, workers: int = 1, engine: str = "local",
                ray_address: str | None = None) -> SkillData:
        """n example solutions: random targets solved by the oracle, failures discarded and
        replaced, or n points of the pool's solutions (a random subsample, as in §V-A1).

        The random targets come in chunks of :attr:`chunk_size` whose draws depend on (seed,
        chunk index) only, so the data are the first n solved targets of one stream: a larger n
        extends it, and an interrupted run resumes (see :mod:`.generate`).

        Args:
            n: number of points.
            seed: seed of the targets and of the oracle's starts.
            cache_dir: cache folder (default ``$TORCHMANIFOLD_DATA`` or ``data/``; the shipped
                ``data/shipped`` files are read too), or False to skip the cache.
            progress: one progress bar while the oracle works.
            refresh: regenerate, replacing a cached file (even one made with another key).
            workers: chunks solved at once in worker processes (forked, one thread each); the
                data are bit-identical to one worker's. With ``engine="ray"``: chunks in flight
                (1: one per CPU of the Ray cluster).
            engine: ``"local"`` (this machine) or ``"ray"`` (Ray tasks, the ``ray`` extra: the
                Ray initialised in this process, else a local one or the cluster at
                ``ray_address``); the data are bit-identical either way.
            ray_address: an existing Ray cluster's address (``engine="ray"``; None: local).

        Returns:
            SkillData with N = n points, the robot's limits and ``meta["at_limit"]``.

        Raises:
            CacheMismatchError: the cache file of this skill name and seed holds data of another
                cost, task, robot, sampler or oracle setting (it names which).
        """
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ValueError(f"n: expected a positive integer, got {n!r}")
        if self.pool is not None:
            full = self.pool_dataset(cache_dir=cache_dir, progress=progress, refresh=refresh,
                                     workers=workers, engine=engine, ray_address=ray_address)
            if n > len(full):
                raise ValueError(f"n: the {self.name} pool has {len(full)} solved targets, "
                                 f"asked for {n}")
            idx = torch.randperm(len(full), generator=torch.Generator().manual_seed(seed))[:n]
            data = full.subset(idx)
            data.traj = torch.arange(n)
            data.meta = {**full.meta, "kind": "subsample", "n": n, "seed": seed}
            return self.with_limits(data)
        chunk = self.chunk_size
        rows, made = run_stream(lambda c: self.chunk_rows("random", seed, c), files=self._files("random", seed, chunk, cache_dir),
                                need=n, refresh=refresh, progress=progress,
                                desc=f"oracle {self.name}", workers=workers, engine=engine,
                                ray_address=ray_address)
        ok = rows["ok"]
        idx = ok.nonzero().squeeze(-1)[:n]
        tried = int(idx[-1]) + 1                        # rows of the stream the n points used
        data = SkillData(q=rows["q"][idx], x=rows["x"][idx], traj=torch.arange(n),
                         cost=rows["cost"][idx], skill=self.name,
                         meta={"kind": "random", "n": n, "seed": seed,
                               "success_rate": n / tried, "ties": int(rows["tie"][idx].sum()),
                               "chunk": chunk, **_audit_meta(rows, idx)})
        if made:
            self._warn_ties(data.meta["ties"], n)
        self._warn_audit(data.meta)
        return self.with_limits(data)

    def __repr__(self) -> str:
        return f"Skill(name={self.name!r}, robot={self.robot.name!r}, D={self.dim}, m={self.task_dim})"
