"""Speed of the Python package against the Rust it runs (`python bench.py`; run it on a quiet machine).

1. `evaluate` from Python against the same engine timed from Rust (`_native._time_kernel`: the
   batch already in Rust, no conversion, no chunking) and against `coordinator bench --part
   simulator` (the kernel alone, one core): per-call overhead at n = 1, designs/s at n = 1, 100,
   10,000, on one thread and on every core.
2. pymoo's NSGA-II on `SuspensionProblem` against `optimize` at the same budget (pop 100 x 250
   generations, passive, seed 1): wall time and hypervolume (normalised as the run records it).
3. How soon a long `evaluate` answers Ctrl-C.

Medians of repeated runs; the load average is printed beside them."""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import sys

# The installed package, not the source folder beside this script (which lacks the extension).
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

import suspension_opt as so  # noqa: E402
from suspension_opt import _native  # noqa: E402

KIND = "passive"


def designs(n: int, seed: int = 7) -> np.ndarray:
    space = so.design_space(KIND)
    lo, hi = np.array([v[1] for v in space]), np.array([v[2] for v in space])
    return lo + np.random.default_rng(seed).random((n, len(space))) * (hi - lo)


def median_seconds(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        f()
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def cli_simulator_rate(coordinator: Path) -> float | None:
    """`coordinator bench --part simulator`'s passive rk4 evaluations/s (one core), if the binary is there."""
    if not coordinator.exists():
        return None
    out = subprocess.run([str(coordinator), "bench", "--part", "simulator"], capture_output=True, text=True,
                         check=True).stdout
    row = re.search(r"^\| passive \| rk4 \| (\d+) \|", out, re.M)
    return float(row.group(1)) if row else None


def bench_evaluate(threads_list, repeats: int, coordinator: Path) -> None:
    print(f"## evaluate ({KIND}, R1, 5 s at dt = 1 ms, kernel {so.SIMD}; {load()})")
    cli = cli_simulator_rate(coordinator)
    if cli:
        print(f"coordinator bench --part simulator (one core, kernel alone): {cli:,.0f} designs/s")
    print("| threads | n | Python: us/call | Rust engine: us/call | overhead us/call | Python designs/s | "
          "Rust designs/s | Python / Rust |")
    print("|---|---|---|---|---|---|---|---|")
    for threads in threads_list:
        for n in (1, 100, 10_000):
            X = designs(n)
            r = max(3, repeats * 1000 // max(n, 100)) if n < 10_000 else repeats
            so.evaluate(KIND, X, threads=threads)  # the problem built and cached once
            py = median_seconds(lambda: so.evaluate(KIND, X, threads=threads), r)
            rust = float(np.median(_native._time_kernel(KIND, X, threads, r)))
            print(f"| {threads} | {n:,} | {1e6 * py:,.1f} | {1e6 * rust:,.1f} | {1e6 * (py - rust):,.1f} | "
                  f"{n / py:,.0f} | {n / rust:,.0f} | {100 * rust / py:.1f} % |")
    print(f"({load()})")


def hypervolume_2d(front, ideal, nadir, reference=1.1):
    f = (np.asarray(front, dtype=float) - ideal) / (np.asarray(nadir) - ideal)
    f = f[np.all(f < reference, axis=1)]
    f = f[np.lexsort((f[:, 1], f[:, 0]))]
    area, best = 0.0, reference
    for x, y in f:
        if y < best:
            area += (reference - x) * (best - y)
            best = y
    return area


def bench_pymoo(seeds) -> None:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    from suspension_opt.pymoo import SuspensionProblem

    print(f"\n## NSGA-II, passive, pop 100 x 250 generations (25,000 evaluations), every core ({load()})")
    print("| seed | optimize: s | optimize: hv | pymoo on SuspensionProblem: s | pymoo: hv | pymoo / ours |")
    print("|---|---|---|---|---|---|")
    for seed in seeds:
        with tempfile.TemporaryDirectory() as out:
            started = time.perf_counter()
            ours = so.optimize(kind=KIND, pop=100, generations=250, seed=seed, out=out, progress=False, plots=False)
            ours_s = time.perf_counter() - started
            norm = json.loads((Path(out) / "front.json").read_text())["hypervolume_normalisation"]
        started = time.perf_counter()
        res = minimize(SuspensionProblem(KIND), NSGA2(pop_size=100), ("n_gen", 250), seed=seed)
        theirs_s = time.perf_counter() - started
        feasible = res.F[np.all(res.G <= 0, axis=1)]
        hv = hypervolume_2d(feasible, np.array(norm["ideal"]), np.array(norm["nadir"]))
        print(f"| {seed} | {ours_s:.2f} | {ours.hypervolume:.5f} | {theirs_s:.2f} | {hv:.5f} | "
              f"{100 * hv / ours.hypervolume:.2f} % |")
    print(f"({load()})")


def bench_interrupt(trials: int) -> None:
    X = np.tile(designs(1), (400_000, 1))
    delays = []
    for _ in range(trials):
        fired = []
        timer = threading.Timer(0.3, lambda: (fired.append(time.perf_counter()), os.kill(os.getpid(), signal.SIGINT)))
        timer.start()
        try:
            so.evaluate(KIND, X)
        except KeyboardInterrupt:
            delays.append(time.perf_counter() - fired[0])
        finally:
            timer.cancel()
    print(f"\n## Ctrl-C during evaluate of 400,000 designs: answered after {1e3 * max(delays):.0f} ms at most "
          f"(median {1e3 * float(np.median(delays)):.0f} ms, {trials} trials)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=5, help="repeats of the largest batch (default 5)")
    parser.add_argument("--coordinator", type=Path,
                        default=Path(os.environ.get("CARGO_TARGET_DIR", "target")) / "release" / "coordinator")
    parser.add_argument("--part", choices=["evaluate", "pymoo", "interrupt", "all"], default="all")
    parser.add_argument("--seeds", type=int, default=3, help="seeds of the pymoo comparison (default 3)")
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    print(f"CPU: {cpu_name()}, {cores} cores")
    if args.part in ("evaluate", "all"):
        bench_evaluate(sorted({1, cores}), args.repeat, args.coordinator)
    if args.part in ("pymoo", "all"):
        bench_pymoo(range(1, args.seeds + 1))
    if args.part in ("interrupt", "all"):
        bench_interrupt(5)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


if __name__ == "__main__":
    main()
