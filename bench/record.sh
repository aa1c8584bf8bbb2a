#!/usr/bin/env bash
# The results of record: every benchmark script once, in the modes the documentation quotes,
# writing bench/results/*.json (then `mkdocs build` renders them). Run it from the repository
# root on a quiet machine; a baseline checkout (e.g. `git worktree add /tmp/base <rev>`) is
# what bench_before_after.py compares this one with.
#   usage: bench/record.sh /path/to/baseline/checkout
set -euo pipefail
cd "$(dirname "$0")/.."
baseline=${1:?usage: bench/record.sh /path/to/baseline/checkout}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MPLBACKEND=Agg PYTHONUNBUFFERED=1
run() { echo "== $* ($(date +%T), load $(cut -d' ' -f1-3 /proc/loadavg))"; python "$@" > /dev/null; }
run bench/bench_import.py --quick
run bench/bench_import.py --quick --cli
run bench/bench_lfd.py --quick
run bench/bench_obstacles.py --quick
run bench/bench_oracle.py --quick
run bench/bench_control.py --quick
run bench/bench_geodesic.py --quick
run bench/bench_geodesic.py --batching --rounds 5
run bench/bench_device.py --quick
run bench/bench_fit.py --quick
run bench/bench_fit.py --only solvers
run bench/bench_fit.py --quick --only dimension
run bench/bench_before_after.py --baseline "$baseline" --rounds 5
run bench/bench_before_after.py --baseline "$baseline" --demonstrations --rounds 11
