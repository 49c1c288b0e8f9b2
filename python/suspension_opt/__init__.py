"""The 8-DOF full-car suspension model and its NSGA-II optimizer, from Python.

Everything runs the project's Rust code (the same as `coordinator simulate` and `coordinator run`,
bit for bit):

- `simulate(kind, design, ...)`: one design over a road; objectives, constraints, metrics, trace.
- `design_space(kind, layout)`: the variables' names and bounds, in order.
- `evaluate(kind, X, ...)`: a batch of designs on every core, `(F, G)` as the optimizer scores them.
- `optimize(...)`: the project's NSGA-II, directly, in-process over Zenoh, or on a router's workers.
- `load(dir)`: a `coordinator run --out DIR` folder as the same result type.
- `Problem(fn, variables=..., objectives=..., constraints=...)`: your own model as a Python
  function `fn(X) -> (F, G)`; `optimize(problem=Problem(...))` runs our NSGA-II on it here.
- `serve(name, fn, ..., connect=...)`: the function served over the bus by the Rust worker's loop
  (also `python -m suspension_opt.worker module:function ...`).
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
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native, _progress
from ._results import OptimizeResult, Simulation, load

__all__ = ["simulate", "design_space", "evaluate", "optimize", "load", "Simulation", "OptimizeResult",
           "Problem", "serve", "KINDS", "SIMD"]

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


Variables = Union[Sequence[Union[str, Tuple[str, float, float]]], Mapping[str, Tuple[float, float]]]


def _variables(variables, need_bounds: bool) -> List[Tuple[str, Optional[float], Optional[float]]]:
    """`variables` as `[(name, lower, upper)]` (bounds None for a name alone), each item checked."""
    form = "a list of names or (name, lower, upper) tuples, or a dict of name: (lower, upper)"
    if isinstance(variables, Mapping):
        items = []
        for name, bounds in variables.items():
            if not (isinstance(bounds, (tuple, list)) and len(bounds) == 2):
                raise ValueError(f"variables[{name!r}] must be (lower, upper), got {bounds!r}")
            items.append((name, *bounds))
    elif isinstance(variables, (list, tuple)):
        items = list(variables)
    else:
        raise ValueError(f"variables must be {form}, got {type(variables).__name__}")
    out = []
    for item in items:
        if isinstance(item, str):
            if need_bounds:
                raise ValueError(f"variable {item!r} has no bounds: a Problem needs (name, lower, upper) for each")
            out.append((item, None, None))
        elif isinstance(item, (tuple, list)) and len(item) == 3 and isinstance(item[0], str):
            name = item[0]
            out.append((name, _number(f"variable {name!r}: lower", item[1]), _number(f"variable {name!r}: upper",
                                                                                     item[2])))
        else:
            raise ValueError(f"variables must be {form}; {item!r} is neither")
    return out


def _names(what: str, names) -> List[str]:
    if names is None:
        return []
    if isinstance(names, str):
        return [names]
    if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{what} must be a list of names, got {names!r}")
    return list(names)


def _model_name(fn) -> str:
    """The function's own name where it is a valid model name, else `python_model`."""
    name = getattr(fn, "__name__", "")
    ok = 0 < len(name) <= 64 and all(c.isascii() and (c.isalnum() or c in "_.-") for c in name)
    return name if ok else "python_model"


def _model(name: Optional[str], fn, variables, objectives, constraints, batch: bool,
           need_bounds: bool) -> "_native._Model":
    """The native model, checked: a ValueError names the bad name, range or argument."""
    if name is not None and not isinstance(name, str):
        raise ValueError(f"name must be a string, got {name!r}")
    if not callable(fn):
        raise ValueError(f"fn is not callable: got {type(fn).__name__} {fn!r:.60}")
    return _native._Model(_model_name(fn) if name is None else name, fn, _variables(variables, need_bounds),
                          _names("objectives", objectives), _names("constraints", constraints), bool(batch))


class Problem:
    """Your own model as a Python function, for `optimize(problem=Problem(...))`.

    `fn(X) -> (F, G)` takes a 2-D float64 array (n x n_var, columns in the order of `variables`)
    and returns `F` (n x n_obj, minimised) and `G` (n x n_con, `g <= 0` feasible; return `F`
    alone, `(F,)` or `(F, None)` when there are no constraints). With `batch=False`, `fn(x)` takes
    one 1-D design and returns `(f, g)`. `variables` is a list of `(name, lower, upper)` tuples or
    a dict `{name: (lower, upper)}`; `objectives` and `constraints` lists of names. `name` is the
    model's name (default: the function's). A candidate the function cannot score (an exception,
    a NaN, the wrong shape) fails alone, with its reason counted in `failed_evaluations`."""

    def __init__(self, fn: Callable, variables: Variables, objectives: Sequence[str],
                 constraints: Sequence[str] = (), *, batch: bool = True, name: Optional[str] = None):
        self._native = _model(name, fn, variables, objectives, constraints, batch, need_bounds=True)
        self.fn = fn

    name = property(lambda self: self._native.name)
    batch = property(lambda self: self._native.batch)
    variables = property(lambda self: [(n, lo, hi) for n, lo, hi in self._native.variables])
    objectives = property(lambda self: list(self._native.objectives))
    constraints = property(lambda self: list(self._native.constraints))

    def evaluate(self, X, *, threads: int = 1) -> Tuple[np.ndarray, np.ndarray, List[Optional[str]]]:
        """Scores the rows of `X` as a run does: `(F, G, reasons)`, a failed row NaN with its reason
        (`None` where it was scored)."""
        X = np.ascontiguousarray(np.asarray(X, dtype=np.float64))
        if X.ndim != 2:
            raise ValueError(f"X must be a 2-D array (n x {len(self.variables)}), got shape {X.shape}")
        return self._native._evaluate(X, int(threads))

    def __repr__(self) -> str:
        return (f"Problem({self.name}: variables {[v[0] for v in self.variables]}, objectives {self.objectives}, "
                f"constraints {self.constraints}, batch={self.batch})")


def serve(name: Optional[str], fn: Callable, variables: Variables, objectives: Sequence[str],
          constraints: Sequence[str] = (), *, connect=None, zenoh_config=None, batch: bool = True,
          threads: Optional[int] = None, once: bool = False, run: Optional[str] = None,
          worker_name: Optional[str] = None) -> None:
    """Serves `fn` over the bus as the model `name` (None: the function's name) with the Rust
    worker's own loop: any run of `--problem external:NAME` with these names is served; runs with
    other names, or other problems, are skipped.

    `fn` is called as for `Problem` (the run's coordinator sets the bounds, so `variables` may be
    names alone). `connect` is the router (`"tcp/HOST:7447"`, or a list), `zenoh_config` a Zenoh
    configuration file (TLS, user/password). `threads` (default 1) calls at once, each taking the
    GIL for its call only: more helps a function that releases it. `once` returns when the run
    served ends; `run` serves that run id only; `worker_name` names the worker in logs.
    Runs until Ctrl-C, which stops serving within a second and raises KeyboardInterrupt."""
    model = _model(name, fn, variables, objectives, constraints, batch, need_bounds=False)
    _serve_model(model, connect=connect, zenoh_config=zenoh_config, threads=threads, once=once, run=run,
                 worker_name=worker_name)


def _serve_model(model, *, connect, zenoh_config, threads, once, run, worker_name) -> None:
    if isinstance(connect, str):
        connect = [connect]
    if threads is not None and (not isinstance(threads, (int, np.integer)) or isinstance(threads, bool)
                                or threads < 1):
        raise ValueError(f"threads must be a whole number >= 1 or None, got {threads!r}")
    _native.serve(model, connect=list(connect or []),
                  zenoh_config=None if zenoh_config is None else os.fspath(zenoh_config),
                  threads=None if threads is None else int(threads), once=bool(once), run=run, name=worker_name)


def optimize(problem: "str | Problem" = "suspension", kind: Optional[str] = None, pop: Optional[int] = None,
             generations: Optional[int] = None, seed: Optional[int] = None, *, config=None,
             connect=None, zenoh_config=None, pipeline: Optional[int] = None, out=None,
             progress: bool = True, mode: Optional[str] = None, threads: Optional[int] = None,
             plots: Optional[bool] = None, **scenario) -> "OptimizeResult | Dict[str, OptimizeResult]":
    """Runs the project's NSGA-II as `coordinator run` does (the same seed gives the same bits).

    `problem` is `"suspension"` (the default), a benchmark (`"zdt1"`, ...), or a `Problem`: your
    own function, evaluated in this process (on `threads` threads, default 1) as `coordinator run
    --direct --problem external:NAME` evaluates a program.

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
    model = None
    if isinstance(problem, Problem):
        given = [k for k in ("road", "speed_mps", "t_end_s", "dt_s", "integrator", "vehicle", "layout")
                 if k in scenario]
        if kind is not None or given:
            raise ValueError(f"{'kind' if kind is not None else given[0]} is for the suspension, not a Problem")
        model, problem = problem._native, None
    elif not isinstance(problem, str):
        raise ValueError(f"problem must be a name (suspension, zdt1, ...) or a Problem, got {type(problem).__name__}")
    config_path = config_json = None
    if config is None:
        kind = "passive" if kind is None and model is None else kind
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
            on_event=_progress.events(sink), model=model,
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
