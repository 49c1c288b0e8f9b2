"""What serving a Python function over the bus costs (`python bench_serve.py`; on a quiet machine).

1. Overhead per evaluation of a function that does nothing (`tests/models/toy_model.py`, `zero`
   and `zero_one`): a run through a router and one Python worker (`python -m
   suspension_opt.worker`) against the same run with `optimize(problem=Problem(fn))` in this
   process (no bus), batched and one design per call.
2. Efficiency with 1, 2 and 4 Python workers on a function that sleeps 10 ms per design
   (`sleepy`, batched, and `sleepy_one`): ideal = designs x 10 ms / workers, efficiency =
   ideal / the run's wall time.

The router is zenohd where installed (deploy/zenoh/install-zenohd.sh), else `coordinator router`.
A run's time is the coordinator's own, from the end of its first generation to the end of its
last (`elapsed_s` in history.csv): the steady state, without start-up and the workers finding the
run, so generations - 1 generations are timed. Medians of repeats; the load average beside."""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The installed package, not the source folder beside this script (which lacks the extension).
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

import suspension_opt as so  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
MODULE = HERE / "tests" / "models" / "toy_model.py"
sys.path.insert(0, str(MODULE.parent))
sys.path.insert(0, str(HERE / "tests"))
import toy_model  # noqa: E402
from conftest import router  # noqa: E402

FLAGS = ["--variables", "a=0:1,b=-2:2", "--objectives", "f1,f2", "--constraints", "g1"]


def load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def elapsed(out: Path) -> float:
    """From the end of the first generation to the end of the last, s."""
    with (out / "history.csv").open() as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["elapsed_s"]) - float(rows[0]["elapsed_s"])


def bus_run(bin_dir: Path, function: str, batch: bool, workers: int, pop: int, generations: int) -> float:
    """A run with `workers` Python workers serving `function`: the coordinator's wall time, s."""
    with tempfile.TemporaryDirectory() as tmp, open(Path(tmp) / "log", "w") as log:
        with router(bin_dir, log) as endpoint:
            procs = [subprocess.Popen([sys.executable, "-m", "suspension_opt.worker", f"{MODULE}:{function}",
                                       "--variables", "a,b", "--objectives", "f1,f2", "--constraints", "g1",
                                       "--name", "toy", "--connect", endpoint, *([] if batch else ["--no-batch"])],
                                      stdout=log, stderr=log, cwd=tmp) for _ in range(workers)]
            try:
                time.sleep(1.0)  # the workers on the bus before the run starts
                # (from tmp: in this folder `suspension_opt` would be the source, without its extension)
                if any(p.poll() is not None for p in procs):
                    raise RuntimeError(f"a worker exited: {(Path(tmp) / 'log').read_text()[-2000:]}")
                out = Path(tmp) / "out"
                subprocess.run([str(bin_dir / "coordinator"), "run", "--connect", endpoint, "--problem",
                                "external:toy", *FLAGS, "--pop", str(pop), "--generations", str(generations),
                                "--out", str(out), "--quiet", "--no-plots"], check=True, stdout=log, stderr=log,
                               timeout=600)
                return elapsed(out)
            finally:
                for p in procs:
                    p.terminate()
                for p in procs:
                    p.wait(timeout=30)


def local_run(fn, batch: bool, pop: int, generations: int) -> float:
    problem = so.Problem(fn, [("a", 0.0, 1.0), ("b", -2.0, 2.0)], ["f1", "f2"], ["g1"], batch=batch, name="toy")
    with tempfile.TemporaryDirectory() as tmp:
        so.optimize(problem=problem, pop=pop, generations=generations, out=tmp, progress=False, plots=False)
        return elapsed(Path(tmp))


def bench_overhead(bin_dir: Path, pop: int, generations: int, repeats: int) -> None:
    n = pop * (generations - 1)
    print(f"## overhead per evaluation, a function that does nothing (pop {pop} x {generations} generations, "
          f"{n} evaluations timed, one Python worker; {load()})")
    print("| calls | here, no bus: us/evaluation | through the router: us/evaluation | bus overhead: us/evaluation |")
    print("|---|---|---|---|")
    for batch, fn, name in ((True, toy_model.zero, "zero"), (False, toy_model.zero_one, "zero_one")):
        here = float(np.median([local_run(fn, batch, pop, generations) for _ in range(repeats)]))
        bus = float(np.median([bus_run(bin_dir, name, batch, 1, pop, generations) for _ in range(repeats)]))
        label = "fn(X) per lease" if batch else "fn(x) per design"
        print(f"| {label} | {here / n * 1e6:.0f} | {bus / n * 1e6:.0f} | {(bus - here) / n * 1e6:.0f} |", flush=True)


def bench_efficiency(bin_dir: Path, pop: int, generations: int, repeats: int) -> None:
    n = pop * (generations - 1)
    print(f"\n## efficiency, 10 ms per design (pop {pop} x {generations} generations, {n} designs timed; "
          f"{os.cpu_count()} cores; {load()})")
    print("| calls | workers | ideal s | measured s | efficiency |")
    print("|---|---|---|---|---|")
    for batch, name in ((True, "sleepy"), (False, "sleepy_one")):
        for workers in (1, 2, 4):
            ideal = n * 0.010 / workers
            took = float(np.median([bus_run(bin_dir, name, batch, workers, pop, generations)
                                    for _ in range(repeats)]))
            label = "fn(X) per lease" if batch else "fn(x) per design"
            print(f"| {label} | {workers} | {ideal:.2f} | {took:.2f} | {ideal / took:.0%} |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bin", type=Path, default=Path(os.environ.get("SUSPENSION_BIN", REPO / "target" / "release")))
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--part", choices=["overhead", "efficiency", "all"], default="all")
    args = p.parse_args()
    if args.part in ("overhead", "all"):
        bench_overhead(args.bin, 100, 20, args.repeats)
    if args.part in ("efficiency", "all"):
        bench_efficiency(args.bin, 32, 10, args.repeats)


if __name__ == "__main__":
    main()
