"""``bench_before_after.py --oracle``: the oracle's dataset generation, this checkout against the
baseline, on the same targets, interleaved rounds, one thread.

Workloads: the 7-DoF user case of examples/ (arm7.urdf, skill reach7: a joint-quadratic cost),
``dataset(300)``, and kuka_tray, ``dataset(100)`` (``--quick``: 100 and 50), seed 0, no cache.
Per workload: the seconds of each checkout (median of the rounds), their ratio (median of the
rounds' ratios), this checkout's audit (targets re-solved by the full search, cheaper states
found), the largest cost difference between the two on the targets both datasets hold and
how many differ by more than 1e-6 · (1 + |J|), and this checkout's largest residual and limit violations.
"""
from __future__ import annotations

import importlib
import statistics
import tempfile
import time
from pathlib import Path

import torch
import yaml
from common import REPO, git_state, section, table, write

EXAMPLES = REPO / "examples" / "my_configs"


def arm7_reach(tm):
    """The user case's skill, built by ``tm`` (either checkout) from the YAML files."""
    registry = importlib.import_module(tm.__name__ + ".robots.registry")
    config = importlib.import_module(tm.__name__ + ".skills.config")
    robot = registry.robot_from_config(
        yaml.safe_load((EXAMPLES / "robot" / "arm7.yaml").read_text()),
        base_dirs=[EXAMPLES / "robot"])
    spec = yaml.safe_load((EXAMPLES / "skill" / "reach7.yaml").read_text())
    return config.skill_from_config(spec, robot, base_dirs=[EXAMPLES / "skill"])


def oracle(args, baseline_package) -> None:
    torch.set_num_threads(1)
    import torchmanifold as tm_new
    sizes = {"arm7_reach7": 100 if args.quick else 300, "kuka_tray": 50 if args.quick else 100}
    with tempfile.TemporaryDirectory() as tmp:
        tm_base = baseline_package(args.baseline.resolve(), Path(tmp))
        skills = {code: {"arm7_reach7": arm7_reach(tm), "kuka_tray": tm.load_skill("kuka_tray")}
                  for code, tm in (("baseline", tm_base), ("this", tm_new))}
        times = {(w, c): [] for w in sizes for c in skills}
        data = {}
        for r in range(args.rounds):
            for w, n in sizes.items():
                for code in (("baseline", "this") if r % 2 == 0 else ("this", "baseline")):
                    t0 = time.perf_counter()
                    data[w, code] = skills[code][w].dataset(n, seed=0, cache_dir=False,
                                                            progress=False)
                    times[w, code].append(time.perf_counter() - t0)
                    print(f"round {r} {w} {code}: {times[w, code][-1]:.2f} s", flush=True)
    rows = []
    for w in sizes:
        base, new = data[w, "baseline"], data[w, "this"]
        # the same target stream; a target one checkout solved and the other did not shifts
        # the rest, so the costs are compared on the targets both datasets hold
        match = (new.x[:, None, :] == base.x[None, :, :]).all(-1)
        both = match.any(1)
        dj = (new.cost[both] - base.cost[match[both].float().argmax(1)]).abs()
        ref = base.cost[match[both].float().argmax(1)]
        skill = skills["this"][w]
        rows.append({
            "workload": w, "targets": sizes[w],
            "baseline_s": statistics.median(times[w, "baseline"]),
            "this_s": statistics.median(times[w, "this"]),
            "ratio": statistics.median(b / t for b, t in zip(times[w, "baseline"],
                                                             times[w, "this"])),
            "audited": new.meta["audited"], "audit_cheaper": new.meta["audit_cheaper"],
            "max_cost_diff": float(dj.max()),
            "compared": int(both.sum()),
            "costs_differ": int((dj > 1e-6 * (1 + ref.abs())).sum()),
            "max_residual": float((skill.task(new.q) - new.x).norm(dim=1).max()),
            "outside_limits": int((~skill.robot.within_limits(new.q)).sum())})
    cols = list(rows[0])
    print(table(rows, cols))
    sections = [section("oracle", rows, cols, ratio_columns=["ratio"],
                        note=f"median over {args.rounds} interleaved rounds, one thread; "
                             f"ratio = baseline / this (> 1: this checkout is faster); "
                             f"baseline: {args.baseline}")]
    print("saved", write("before_after_oracle", sections, vars(args),
                         extra={"times": {f"{w}/{c}": v for (w, c), v in times.items()},
                                "baseline_commit": git_state(args.baseline.resolve())[0]}))
