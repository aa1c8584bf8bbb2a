"""Start-up cost: ``import torchmanifold`` against ``import torch``, and the CLI's time to its
first line of work.

Every command runs in a fresh interpreter, the commands interleaved round by round (so a busy
machine slows them alike), ``--repeat`` rounds; the table gives the median and best wall time of
each, its difference to ``python -c "import torch"`` and the ratio. The CLI commands stop at a
config error (``model.d=-1``: the value is checked by the pipeline; ``modle.d=2``: a misspelt
key, rejected by Hydra), so they time the start-up alone. They run in a temporary folder, so
nothing is written into the repository.

    python bench/bench_import.py              # imports only
    python bench/bench_import.py --cli        # also train.py / plan.py start-up (slower)

Writes bench/results/import.json.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import table, write

REPO = Path(__file__).resolve().parents[1]

IMPORTS = [
    ("import torch", ["-c", "import torch"]),
    ("import torchmanifold", ["-c", "import torchmanifold"]),
    # what the import defers: pytorch-kinematics (and its matplotlib) load with the first robot
    ("import torchmanifold; load_robot('arm3')",
     ["-c", "import torchmanifold as tm; tm.load_robot('arm3')"]),
]

CLI = [
    ("train.py model.d=-1 (value error)", [str(REPO / "train.py"), "model.d=-1"]),
    ("train.py modle.d=2 (unknown key)", [str(REPO / "train.py"), "modle.d=2"]),
    ("plan.py queries.n=0 (value error)", [str(REPO / "plan.py"), "queries.n=0"]),
]


def run_once(args: list[str], cwd: str) -> float:
    """Wall time of ``python <args>`` in a fresh interpreter (its exit status is not checked: the
    CLI commands are meant to fail)."""
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MPLBACKEND="Agg", TORCHMANIFOLD_DATA=str(Path(cwd) / "data"))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="rounds (fresh interpreters each)")
    parser.add_argument("--cli", action="store_true", help="also time train.py / plan.py start-up")
    parser.add_argument("--cli-repeat", type=int, default=3)
    args = parser.parse_args()

    commands = IMPORTS + (CLI if args.cli else [])
    times: dict[str, list[float]] = {label: [] for label, _ in commands}
    with tempfile.TemporaryDirectory(prefix="bench_import_") as cwd:
        for r in range(args.repeat):
            for label, cmd in commands:
                if label in dict(CLI) and r >= args.cli_repeat:
                    continue
                times[label].append(run_once(cmd, cwd))

    torch_median = statistics.median(times["import torch"])
    rows = []
    for label, cmd in commands:
        ts = times[label]
        med = statistics.median(ts)
        rows.append({"command": label, "runs": len(ts), "median_s": med, "min_s": min(ts),
                     "minus_torch_s": med - torch_median, "ratio_to_torch": med / torch_median,
                     "argv": ["python", *cmd]})
    print(table(rows, ["command", "runs", "median_s", "min_s", "minus_torch_s",
                       "ratio_to_torch"]))
    tm = next(r for r in rows if r["command"] == "import torchmanifold")
    print(f"\nimport torchmanifold costs {tm['minus_torch_s']:+.2f} s over import torch "
          f"(target: at most +1 s)")
    print(f"wrote {write('import', rows)}")


if __name__ == "__main__":
    main()
