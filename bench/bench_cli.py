"""URDF to planner: ``train.py`` and ``plan.py`` wall time for a user's 7-DoF arm, this checkout
against another one (e.g. an export of main), interleaved.

The user case: examples/arm7.urdf with examples/my_configs (robot arm7, skill reach7), copied
into a fresh temporary folder outside the repository as a user would, then

    python train.py --config-dir <dir>/my_configs robot=arm7 skill=reach7 data.n=300 model.d=auto
    python plan.py checkpoint=<the checkpoint it printed>            # 10 random queries

Each round runs, for every checkout in turn (the order alternates between rounds): train.py
with no cached data (the oracle solves the 300 targets), train.py again with the data cached
(everything but the oracle's solve), and plan.py from the first run's checkpoint. The split comes
from the runs' own summaries: ``data`` (the oracle's data and the graph), ``run`` (the pipeline's
``run`` from start to summary), and the rest of the wall time, ``start-up`` (interpreter,
imports, Hydra's composition, teardown). One thread per process; other work on the machine
slows every command alike within a round, so compare medians within one run of this script;
the CPU time (user + system) of each process is given beside its wall time.

    python bench/bench_cli.py --baseline /tmp/base25            # 3 rounds
    python bench/bench_cli.py --baseline /tmp/base25 --repeat 5

Writes bench/results/cli.json.
"""
from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import section, table, write

REPO = Path(__file__).resolve().parents[1]
TRAIN_ARGS = ["robot=arm7", "skill=reach7", "data.n=300", "model.d=auto"]


def _user_dir(root: Path, examples: Path) -> Path:
    """A user's folder: my_configs/ and arm7.urdf, as the user case copies them."""
    shutil.copytree(examples / "my_configs", root / "my_configs")
    shutil.copy(examples / "arm7.urdf", root / "arm7.urdf")
    return root


def _run(repo: Path, script: str, args: list[str], cwd: Path, data: Path
         ) -> tuple[float, float, str]:
    """(wall seconds, CPU seconds, stdout + stderr) of ``python <repo>/<script> <args>`` in
    ``cwd``. The CPU time (user + system of the child) is the steadier measure when other
    processes share the cores."""
    env = dict(os.environ, PYTHONPATH=str(repo), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MPLBACKEND="Agg", TORCHMANIFOLD_DATA=str(data))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, str(repo / script), *args], cwd=cwd, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{repo / script} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stdout + proc.stderr


def _number(pattern: str, text: str) -> float:
    match = re.search(pattern, text)
    if match is None:
        raise RuntimeError(f"no {pattern!r} in the output:\n{text[-2000:]}")
    return float(match.group(1))


def _train(repo: Path, cwd: Path, data: Path) -> dict:
    wall, cpu, out = _run(repo, "train.py", [f"--config-dir={cwd / 'my_configs'}", *TRAIN_ARGS,
                                             "data.progress=false"], cwd, data)
    run = _number(r"\ntime\s+([\d.]+) s", out)
    row = {"wall_s": wall, "cpu_s": cpu, "run_s": run, "data_s": _number(r"\(data ([\d.]+) s", out),
           "fit_s": _number(r", fit ([\d.]+) s", out), "startup_s": wall - run,
           "d": int(_number(r"d=(\d+), K=", out))}
    choice = re.search(r"d choice ([\d.]+) s", out)       # printed since this work
    row["dchoice_s"] = float(choice.group(1)) if choice else None
    row["checkpoint"] = re.search(r"\ncheckpoint\s+(\S+)", out).group(1)
    return row


def _plan(repo: Path, cwd: Path, data: Path, checkpoint: str) -> dict:
    wall, cpu, out = _run(repo, "plan.py", [f"checkpoint={checkpoint}"], cwd, data)
    run = _number(r"total ([\d.]+) s", out)
    return {"wall_s": wall, "cpu_s": cpu, "run_s": run,
            "queries_s": _number(r"queries ([\d.]+) s", out),
            "planning_s": _number(r"planning ([\d.]+) s", out), "startup_s": wall - run,
            "queries": int(_number(r"\nqueries\s+(\d+)", out))}


def _median(rows: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True,
                        help="the other checkout (its train.py, plan.py and package)")
    parser.add_argument("--repeat", type=int, default=3, help="rounds")
    args = parser.parse_args()
    checkouts = {"baseline": args.baseline.resolve(), "this": REPO}
    runs = {name: {"fresh": [], "cached": [], "plan": []} for name in checkouts}
    for r in range(args.repeat):
        order = list(checkouts) if r % 2 == 0 else list(checkouts)[::-1]
        for name in order:
            repo = checkouts[name]
            with tempfile.TemporaryDirectory(prefix="u7_") as tmp:
                cwd = _user_dir(Path(tmp), REPO / "examples")
                data = Path(tmp) / "data"
                fresh = _train(repo, cwd, data)
                cached = _train(repo, cwd, data)
                plan = _plan(repo, cwd, data, fresh["checkpoint"])
            for kind, row in (("fresh", fresh), ("cached", cached), ("plan", plan)):
                runs[name][kind].append(row)
            print(f"round {r + 1} {name:<8}: train {fresh['wall_s']:.1f} s (data "
                  f"{fresh['data_s']:.1f} s), cached {cached['wall_s']:.1f} s, plan "
                  f"{plan['wall_s']:.1f} s", flush=True)
    rows = []
    for kind, what in (("fresh", "train.py, no cached data"), ("cached", "train.py, data cached"),
                       ("plan", "plan.py, 10 queries")):
        for name in checkouts:
            got = runs[name][kind]
            row = {"command": what, "checkout": name, "wall_s": _median(got, "wall_s"),
                   "cpu_s": _median(got, "cpu_s"), "startup_s": _median(got, "startup_s"),
                   "run_s": _median(got, "run_s")}
            if kind == "plan":
                row.update(queries_s=_median(got, "queries_s"),
                           planning_s=_median(got, "planning_s"))
            else:
                choices = [r["dchoice_s"] for r in got if r["dchoice_s"] is not None]
                row.update(data_s=_median(got, "data_s"), fit_s=_median(got, "fit_s"),
                           dchoice_s=statistics.median(choices) if choices else None,
                           non_oracle_s=_median(got, "wall_s") - _median(got, "data_s"),
                           d=got[0]["d"])
            rows.append(row)
        for key in ("wall", "cpu"):
            rows[-1][f"{key}_ratio"] = rows[-2][f"{key}_s"] / rows[-1][f"{key}_s"]
    cols = ["command", "checkout", "wall_s", "cpu_s", "startup_s", "run_s", "data_s", "fit_s",
            "dchoice_s", "non_oracle_s", "queries_s", "planning_s", "d", "wall_ratio", "cpu_ratio"]
    print(table(rows, cols))
    settings = {"baseline": str(checkouts["baseline"]), "repeat": args.repeat,
                "train_args": TRAIN_ARGS, "plan_args": ["checkpoint=<the fresh run's>"]}
    note = ("medians of interleaved rounds; startup_s = wall_s - run_s (interpreter, imports, "
            "Hydra, teardown); data_s: the oracle's data and the graph; fit_s: the fit, the d "
            "choice (dchoice_s, printed by this checkout only) included; non_oracle_s = wall_s "
            "- data_s; cpu_s: user + system time of the process; *_ratio: baseline / this")
    path = write("cli", [section("URDF to planner (arm7, reach7)", rows, cols, note=note)],
                 settings, extra={"runs": runs})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
