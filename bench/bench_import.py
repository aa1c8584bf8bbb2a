"""Start-up cost: ``import torchmanifold`` against ``import torch``, and the CLI's time to its
first line of work.

Every command runs in a fresh interpreter, the commands interleaved round by round (so a busy
machine slows them alike), ``--repeat`` rounds; the table gives the median and best wall time of
each, its difference to ``python -c "import torch"`` and the ratio, and the same for the median
CPU time (user + system), which other load on the machine inflates less. The CLI commands stop
at a config error (``model.d=-1``: the value is checked by the pipeline; ``modle.d=2``: a misspelt
key, rejected by Hydra), so they time the start-up alone. They run in a temporary folder, so
nothing is written into the repository.

    python bench/bench_import.py              # imports only
    python bench/bench_import.py --cli        # also train.py / plan.py start-up
    python bench/bench_import.py --cli --compare /path/to/other/checkout   # before / after
    python bench/bench_import.py --quick      # 3 rounds (1 of the CLI commands)

With ``--compare`` every command also runs against another checkout of the project (its
package on PYTHONPATH, its train.py / plan.py), interleaved with this one's in the same rounds.

Writes bench/results/import.json; with ``--cli`` import_cli.json, with ``--compare``
import_compare.json (import_cli_compare.json with both), so that each mode keeps its result.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import section, table, write

REPO = Path(__file__).resolve().parents[1]

IMPORTS = [
    ("import torch", ["-c", "import torch"]),
    ("import torchmanifold", ["-c", "import torchmanifold"]),
    # what the import defers: pytorch-kinematics (and its matplotlib) load with the first robot
    ("import torchmanifold; load_robot('arm3')",
     ["-c", "import torchmanifold as tm; tm.load_robot('arm3')"]),
]


def cli(repo: Path) -> list[tuple[str, list[str]]]:
    return [("train.py model.d=-1 (value error)", [str(repo / "train.py"), "model.d=-1"]),
            ("train.py modle.d=2 (unknown key)", [str(repo / "train.py"), "modle.d=2"]),
            ("plan.py queries.n=0 (value error)", [str(repo / "plan.py"), "queries.n=0"])]


def run_once(args: list[str], cwd: str, repo: Path = REPO) -> tuple[float, float]:
    """(wall time, CPU time) of ``python <args>`` in a fresh interpreter with ``repo``'s package
    (its exit status is not checked: the CLI commands are meant to fail). The CPU time (user +
    system of the child) is the steadier measure when other processes share the cores."""
    env = dict(os.environ, PYTHONPATH=str(repo), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MPLBACKEND="Agg", TORCHMANIFOLD_DATA=str(Path(cwd) / "data"))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="rounds (fresh interpreters each)")
    parser.add_argument("--cli", action="store_true", help="also time train.py / plan.py start-up")
    parser.add_argument("--cli-repeat", type=int, default=3)
    parser.add_argument("--compare", action="append", default=[], metavar="CHECKOUT",
                        help="also run every command against this checkout (repeatable)")
    parser.add_argument("--quick", action="store_true",
                        help="3 rounds, 1 of the CLI commands")
    args = parser.parse_args()
    if args.quick:
        args.repeat, args.cli_repeat = 3, 1

    repos = [("this", REPO)] + [(str(Path(c)), Path(c).resolve()) for c in args.compare]
    commands = []                                   # (checkout label, command label, argv, repo)
    for name, repo in repos:
        for label, cmd in IMPORTS + (cli(repo) if args.cli else []):
            commands.append((name, label, cmd, repo, label in dict(cli(repo))))
    times = {(c[0], c[1]): [] for c in commands}
    with tempfile.TemporaryDirectory(prefix="bench_import_") as cwd:
        for r in range(args.repeat):
            for name, label, cmd, repo, is_cli in commands:
                if is_cli and r >= args.cli_repeat:
                    continue
                times[(name, label)].append(run_once(cmd, cwd, repo))

    # torch's import does not depend on the checkout: pool its runs
    pooled = [t for (name, label), ts in times.items() if label == "import torch" for t in ts]
    torch_wall = statistics.median(t[0] for t in pooled)
    torch_cpu = statistics.median(t[1] for t in pooled)
    rows = []
    for name, label, cmd, repo, _ in commands:
        if label == "import torch" and name != "this":
            continue
        ts = times[(name, label)]
        wall, cpu = statistics.median(t[0] for t in ts), statistics.median(t[1] for t in ts)
        rows.append({"checkout": name, "command": label, "runs": len(ts), "median_s": wall,
                     "min_s": min(t[0] for t in ts), "minus_torch_s": wall - torch_wall,
                     "ratio_to_torch": wall / torch_wall, "cpu_s": cpu,
                     "cpu_minus_torch_s": cpu - torch_cpu, "cpu_ratio_to_torch": cpu / torch_cpu,
                     "argv": ["python", *cmd]})
    print(table(rows, ["checkout", "command", "runs", "median_s", "min_s", "minus_torch_s",
                       "ratio_to_torch", "cpu_s", "cpu_minus_torch_s", "cpu_ratio_to_torch"]))
    for r in rows:
        if r["command"] == "import torchmanifold":
            print(f"{r['checkout']}: import torchmanifold costs {r['minus_torch_s']:+.2f} s wall, "
                  f"{r['cpu_minus_torch_s']:+.2f} s CPU over import torch (target: at most +1 s)")
    name = "import" + ("_cli" if args.cli else "") + ("_compare" if args.compare else "")
    note = ("median and best wall time of each command in a fresh interpreter, its difference "
            "to and ratio over `import torch`, and the same for the median CPU time")
    cols = ["checkout", "command", "runs", "median_s", "min_s", "minus_torch_s",
            "ratio_to_torch", "cpu_s", "cpu_minus_torch_s", "cpu_ratio_to_torch"]
    print(f"wrote {write(name, [section('startup', rows, cols, note=note)], vars(args))}")


if __name__ == "__main__":
    main()
