"""Every solver on the CPU and on CUDA, in one process, on the same inputs.

Solvers (a model fitted to a unit-sphere cap, D = 3, d = 2, K = 25, float64 unless --float32):
``tm.geodesic`` (T = 20), ``tm.geodesic`` around obstacle points (Algorithm 2, points mode),
``tm.projection`` (from the nearest training states, and with ``bound=2``), one
``ManifoldController.step`` for B trials, ``DemonstrationPlanner.from_start`` (walk and graph, a
d = 1 model of three planar spiral demonstrations; numpy/scipy on the CPU, torch on CUDA), the
torch k-means (``manifold.rbf.torch_kmeans``, K = 25, what device data gets) and
``tm.fit_manifold`` of N sphere points (K = 25, 2 restarts). Sizes: B = 1, 64, 1024, 16 384 queries; N = 1e3, 1e4, 1e5 points (``--quick``: B up
to 1024, N = 1e3, fewer repeats, for a CPU-only smoke run).

Each row holds the median time over the repeats on each device (CUDA timed between
``torch.cuda.synchronize()`` calls) and the ratio cuda_s / cpu_s (< 1: CUDA is faster) with
its inverse, the speed-up; without a GPU the CUDA columns are null and ``cuda`` reads
"absent". Prints a table and writes bench/results/device.json (``device_float32.json`` with
``--float32``); on a machine without CUDA the file is ``device_cpu_only.json`` (or
``device_float32_cpu_only.json``), so that a CPU-only run never replaces a CUDA result.

Usage: python bench/bench_device.py [--quick] [--float32]
"""
from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
from common import section, table, write

import torchmanifold as tm
from torchmanifold.control import ManifoldController


def sphere_cap(n: int, seed: int) -> torch.Tensor:
    """(n, 3) points on the unit sphere with z > 0.2."""
    g = torch.Generator().manual_seed(seed)
    out = []
    while sum(len(o) for o in out) < n:
        u = torch.randn(2 * n, 3, generator=g, dtype=torch.float64)
        u = u / u.norm(dim=1, keepdim=True)
        out.append(u[u[:, 2] > 0.2])
    return torch.cat(out)[:n]


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_time(fn, device: torch.device, repeat: int) -> float:
    """The median wall time of ``repeat`` calls after one warm-up call."""
    fn()
    sync(device)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def queries(model, b: int, seed: int):
    """b (start, goal) pairs of distinct training states, and b off-manifold states."""
    g = torch.Generator().manual_seed(seed)
    n = len(model.anchors)
    i = torch.randint(0, n, (b,), generator=g)
    j = (i + 1 + torch.randint(0, n - 1, (b,), generator=g)) % n
    a = model.anchors.cpu()
    off = a[i] * (1.0 + 0.1 * torch.randn(b, 1, generator=g, dtype=a.dtype))
    return a[i], a[j], off


def solver_cases(model, dtype):
    """(name, make(device, B) -> a zero-argument call) for the query solvers."""
    obstacle = torch.tensor([[0.0, 0.0, 1.0]], dtype=dtype)           # the cap's pole

    def geodesic(device, b):
        m = copy.deepcopy(model).to(device)
        s, g, _ = (t.to(device, dtype) for t in queries(model, b, 0))
        return lambda: tm.geodesic(m, s, g, num_points=20)

    def obstacles(device, b):
        m = copy.deepcopy(model).to(device)
        s, g, _ = (t.to(device, dtype) for t in queries(model, b, 1))
        pts = obstacle.to(device)
        return lambda: tm.geodesic(m, s, g, num_points=20, obstacles=pts)

    def projection(device, b):
        m = copy.deepcopy(model).to(device)
        _, _, q = (t.to(device, dtype) for t in queries(model, b, 2))
        return lambda: tm.projection(m, q)

    def bounded(device, b):
        m = copy.deepcopy(model).to(device)
        _, _, q = (t.to(device, dtype) for t in queries(model, b, 3))
        return lambda: tm.projection(m, q, bound=2.0)

    def control(device, b):
        m = copy.deepcopy(model).to(device)
        s, g, _ = (t.to(device, dtype) for t in queries(model, b, 4))
        ctl = ManifoldController(m)
        ctl.reset(s, g)
        q = ctl.reference(0.3)[0]
        return lambda: ctl.step(q, 0.3, 1e-3)

    return [("geodesic", geodesic), ("geodesic_obstacles", obstacles),
            ("projection", projection), ("projection_bound", bounded),
            ("controller_step", control)]


def fit_case(dtype):
    def fit(device, n):
        x = sphere_cap(n, seed=7).to(device, dtype)
        return lambda: tm.fit_manifold(x, d=2, num_kernels=25, seed=0, restarts=2)
    return fit


def kmeans_case(dtype):
    from torchmanifold.manifold.rbf import torch_kmeans

    def kmeans(device, n):
        x = sphere_cap(n, seed=8).to(device, dtype)
        return lambda: torch_kmeans(x, 25, seed=0)
    return kmeans


def demonstrations(dtype):
    """Three demonstrations of a planar spiral (d = 1), their model and data (q, traj)."""
    from types import SimpleNamespace
    s = torch.linspace(0.0, 1.0, 100, dtype=torch.float64)
    demos = []
    for k, scale in enumerate((0.97, 1.0, 1.03)):
        r, a = scale * (1.0 + s), 3.0 * s + 0.02 * k
        demos.append(torch.stack([r * a.cos(), r * a.sin()], 1))
    q = torch.cat(demos)
    traj = torch.arange(3).repeat_interleave(100)
    model = tm.fit_manifold(q, d=1, num_kernels=10, seed=0).to(dtype=dtype)
    return model, SimpleNamespace(q=q, traj=traj), demos


def demonstration_case(dtype, method):
    from torchmanifold.planning.demonstration import DemonstrationPlanner
    model, data, demos = demonstrations(dtype)

    def plan(device, b):
        planner = DemonstrationPlanner(copy.deepcopy(model).to(device), data, method=method)
        g = torch.Generator().manual_seed(9)
        starts = demos[1][0] + 0.01 * torch.randn(b, 2, generator=g, dtype=torch.float64)
        starts, goal = starts.to(device, dtype), demos[1][-1].to(device, dtype)
        return lambda: planner.from_start(starts, goal)
    return plan


def run_row(name, size_key, size, make, devices, repeat):
    row = {"solver": name, size_key: size}
    for dev in ("cpu", "cuda"):
        device = devices.get(dev)
        if device is None:
            row[f"{dev}_s"] = None
            continue
        fn = make(device, size)
        row[f"{dev}_s"] = median_time(fn, device, repeat)
    cpu, cuda = row["cpu_s"], row.get("cuda_s")
    row["cuda"] = "present" if cuda is not None else "absent"
    row["cuda_over_cpu"] = cuda / cpu if cuda is not None and cpu else None
    row["speedup"] = cpu / cuda if cuda is not None and cuda > 0 else None
    return row


def main(quick: bool = False, float32: bool = False):
    dtype = torch.float32 if float32 else torch.float64
    devices = {"cpu": torch.device("cpu")}
    if torch.cuda.is_available():
        devices["cuda"] = torch.device("cuda")
    model = tm.fit_manifold(sphere_cap(400, seed=5), d=2, num_kernels=25, seed=0).to(dtype=dtype)
    sizes = [1, 64, 1024] if quick else [1, 64, 1024, 16384]
    points = [1000] if quick else [1000, 10_000, 100_000]
    rows = []
    for name, make in solver_cases(model, dtype):
        for b in sizes:
            repeat = 3 if quick else (5 if b < 16384 else 3)
            if name == "controller_step":
                repeat *= 20                       # a control step is short: more repeats
            rows.append(run_row(name, "B", b, make, devices, repeat))
            print(table(rows[-1:], list(rows[-1])), flush=True)
    for method in ("walk", "graph"):             # CPU: numpy/scipy; CUDA: the torch engine
        make = demonstration_case(dtype, method)
        for b in sizes:
            rows.append(run_row(f"demonstration_{method}", "B", b, make, devices,
                                3 if quick else 5))
            print(table(rows[-1:], list(rows[-1])), flush=True)
    for n in points:
        rows.append(run_row("kmeans_torch", "N", n, kmeans_case(dtype), devices,
                            1 if n >= 10_000 or quick else 3))
        print(table(rows[-1:], list(rows[-1])), flush=True)
    for n in points:
        rows.append(run_row("fit_manifold", "N", n, fit_case(dtype), devices,
                            1 if n >= 10_000 or quick else 3))
        print(table(rows[-1:], list(rows[-1])), flush=True)
    cols = ["solver", "B", "N", "cpu_s", "cuda_s", "cuda_over_cpu", "speedup", "cuda"]
    print(table(rows, cols))
    cuda = "cuda" in devices
    note = ("median wall time on each device; cuda_over_cpu < 1: CUDA is faster" if cuda else
            "no CUDA device on this machine: the CPU times alone, the CUDA columns empty")
    name = "device" + ("_float32" if float32 else "") + ("" if cuda else "_cpu_only")
    settings = {"quick": quick, "float32": float32, "dtype": str(dtype).replace("torch.", ""),
                "sizes_B": sizes, "sizes_N": points}
    print("saved", write(name, [section("solvers", rows, cols, note=note)], settings,
                         device="cpu, cuda" if cuda else "cpu"))
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="B <= 1024, N = 1e3, few repeats")
    parser.add_argument("--float32", action="store_true", help="float32 instead of float64")
    args = parser.parse_args()
    main(args.quick, args.float32)
