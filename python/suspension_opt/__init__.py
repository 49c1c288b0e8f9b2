"""The 8-DOF full-car suspension model and its NSGA-II optimizer, from Python.

Everything runs the project's Rust code (the same as `coordinator simulate` and `coordinator run`,
bit for bit):

- `simulate(kind, design, ...)`: one design over a road; objectives, constraints, metrics, trace.
- `design_space(kind, layout)`: the variables' names and bounds, in order.
- `evaluate(kind, X, ...)`: a batch of designs on every core, `(F, G)` as the optimizer scores them.
- `optimize(...)`: the project's NSGA-II, directly, in-process over Zenoh, or on a router's workers.
- `load(dir)`: a `coordinator run --out DIR` folder as the same result type.
- `suspension_opt.pymoo.SuspensionProblem`: the problem as a pymoo `Problem` (pymoo optional).

Bad input raises `ValueError` naming the variable and its bound (or the road, kind, key);
a long `evaluate` or `optimize` answers Ctrl-C within a second.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Tuple

import numpy as np

from . import _native, _progress
from ._results import OptimizeResult, Simulation, load

__all__ = ["simulate", "design_space", "evaluate", "optimize", "load", "Simulation", "OptimizeResult",
           "KINDS", "SIMD"]

KINDS = ("passive", "active", "semi-active")
#: The kernel variant this process runs on (`SUSPENSION_SIMD` forces one).
SIMD: str = _native.SIMD


def _scenario(road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout) -> dict:
    """The scenario keywords as the native functions take them (numbers as floats)."""
    if isinstance(road, os.PathLike):
        road = os.fspath(road)
    if road is not None and not isinstance(road, str):
        raise ValueError(f"road must be a preset (R1..R7), iso8608:C[:SEED] or a road file path, got {road!r}")
    if vehicle is not None:
        if not isinstance(vehicle, Mapping):
            raise ValueError(f"vehicle must be a dict of Table 1 overrides, got {type(vehicle).__name__}")
        vehicle = {str(k): _number(f"vehicle[{k!r}]", v) for k, v in vehicle.items()}
    return dict(
        road=road,
        speed_mps=None if speed_mps is None else _number("speed_mps", speed_mps),
        t_end_s=None if t_end_s is None else _number("t_end_s", t_end_s),
        dt_s=None if dt_s is None else _number("dt_s", dt_s),
        integrator=integrator,
        vehicle=vehicle,
        layout=layout,
    )


def _number(name: str, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None


def design_space(kind: str, layout: str = "symmetric") -> List[Tuple[str, float, float]]:
    """The design variables of `kind` (`passive`, `active`, `semi-active`) as `(name, lower, upper)`,
    in the order of `X`'s columns. `layout="per-corner"` gives one spring, damper (and gain) per corner."""
    return _native.design_space(kind, layout)


def simulate(kind: str, design: Mapping[str, float], *, road: str = "R1", speed_mps: float = 20.0,
             t_end_s: float = 5.0, dt_s: Optional[float] = None, integrator: str = "rk4",
             vehicle: Optional[Mapping[str, float]] = None, layout: str = "symmetric",
             trace: bool = False) -> Simulation:
    """Simulates one design from rest, as `coordinator simulate` does.

    `design` maps every variable of `design_space(kind, layout)` to its value; `road` is a preset
    (`R1`..`R7`), `iso8608:C:SEED` (classes A-H) or a road TOML file; `vehicle` overrides Table 1
    (`{"i_sx": 450.0}`). `dt_s=None` is the law's own step, as on the CLI: 2 ms for passive and
    active, 1 ms for semi-active. With `trace=True` the result carries the time histories."""
    if not isinstance(design, Mapping):
        raise ValueError(f"design must be a dict of variable names to values, got {type(design).__name__}")
    pairs = [(str(k), _number(f"design[{k!r}]", v)) for k, v in design.items()]
    summary, traced = _native.simulate(kind, pairs, trace=trace,
                                       **_scenario(road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout))
    result = Simulation(objectives=dict(summary["objectives"]), constraints=dict(summary["constraints"]),
                        metrics=dict(summary["metrics"]))
    if traced is not None:
        t_s, channels, names = traced
        result.trace = {"t_s": t_s, **{name: channels[:, j].copy() for j, name in enumerate(names)}}
    return result


def evaluate(kind: str, X, *, road: str = "R1", speed_mps: float = 20.0, t_end_s: float = 5.0,
             dt_s: Optional[float] = None, integrator: str = "rk4",
             vehicle: Optional[Mapping[str, float]] = None,
             layout: str = "symmetric", threads: Optional[int] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Scores the rows of `X` (n x n_var, float64, the columns of `design_space`) as the optimizer
    does: returns `F` (n x 2: max_seat_acc, max_roll) and `G` (n x 2: tyre_deflection,
    suspension_travel; <= 0 is feasible). Runs on the SIMD lane kernel on `threads` threads (None:
    every core) with the GIL released; the bits do not depend on n, the thread count or the row's
    position. A design whose simulation does not stay finite gets NaN objectives and infinite
    constraints."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        n_var = len(design_space(kind, layout))
        raise ValueError(f"X must be a 2-D array (n x {n_var}), got shape {X.shape}")
    if threads is not None and (not isinstance(threads, (int, np.integer)) or threads < 1):
        raise ValueError(f"threads must be a whole number >= 1 or None, got {threads!r}")
    return _native.evaluate(kind, np.ascontiguousarray(X), threads=None if threads is None else int(threads),
                            **_scenario(road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout))


def optimize(problem: str = "suspension", kind: Optional[str] = None, pop: Optional[int] = None,
             generations: Optional[int] = None, seed: Optional[int] = None, *, config=None,
             connect=None, zenoh_config=None, pipeline: Optional[int] = None, out=None,
             progress: bool = True, mode: Optional[str] = None, threads: Optional[int] = None,
             plots: Optional[bool] = None, **scenario) -> "OptimizeResult | Dict[str, OptimizeResult]":
    """Runs the project's NSGA-II as `coordinator run` does (the same seed gives the same bits).

    Without `config`, the defaults are `kind="passive"`, `pop=100`, `generations=250`, `seed=1`,
    `pipeline=0`; with `config` (a TOML file path, or a dict of its tables) unset keywords keep the
    file's values. `kind="all"` runs the three suspensions and returns a dict of results.
    Where evaluations run: `mode="direct"` (this process's threads; the default), `"in-process"`
    (a worker on the run's own Zenoh session, the CLI's default), or on a router's workers with
    `connect="tcp/HOST:7447"` (and `zenoh_config` for TLS or user/password).
    `out` keeps the run's files (those of `coordinator run --out`, plots included unless
    `plots=False`); without it they go to a temporary folder. Scenario keywords (`road`,
    `speed_mps`, `t_end_s`, `dt_s`, `integrator`, `vehicle`, `layout`) are those of `simulate`.

    Ctrl-C stops after the current generation and returns the current front with
    `interrupted=True`; a second Ctrl-C raises KeyboardInterrupt at once."""
    unknown = set(scenario) - {"road", "speed_mps", "t_end_s", "dt_s", "integrator", "vehicle", "layout"}
    if unknown:
        raise TypeError(f"optimize() got unexpected keyword argument(s): {', '.join(sorted(unknown))}")
    config_path = config_json = None
    if config is None:
        kind = "passive" if kind is None else kind
    elif isinstance(config, Mapping):
        config_json = json.dumps(config)
    elif isinstance(config, (str, os.PathLike)):
        config_path = os.fspath(config)
    else:
        raise ValueError(f"config must be a TOML file path or a dict of its tables, got {type(config).__name__}")
    if isinstance(connect, str):
        connect = [connect]
    sink = _progress.make(progress)
    temporary = out is None
    directory = Path(tempfile.mkdtemp(prefix="suspension-opt-")) if temporary else Path(out)
    try:
        stopped = _native.optimize(
            str(directory), problem=problem, kind=kind, pop=pop, generations=generations, seed=seed,
            config_path=config_path, config_json=config_json, mode=mode, connect=list(connect or []),
            zenoh_config=None if zenoh_config is None else os.fspath(zenoh_config), pipeline=pipeline,
            threads=threads, plots=False if temporary and plots is None else plots,
            on_event=_progress.events(sink),
            **_scenario(scenario.get("road"), scenario.get("speed_mps"), scenario.get("t_end_s"),
                        scenario.get("dt_s"), scenario.get("integrator"), scenario.get("vehicle"),
                        scenario.get("layout")))
        if sink is not None:
            sink.close()
        result = load(directory)
        runs = list(result.values()) if isinstance(result, dict) else [result]
        if not isinstance(result, dict):
            result.interrupted = result.interrupted or stopped
        for r in runs:
            if temporary:
                r.directory = None
        return result
    finally:
        if temporary:
            shutil.rmtree(directory, ignore_errors=True)
