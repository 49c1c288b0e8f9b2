"""Result types: one simulated design, and an optimisation's front, history and chosen design
(from `optimize` or read from a CLI run's output folder by `load`)."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

HISTORY_DTYPE = np.dtype(
    [
        ("generation", np.int64),
        ("evaluations", np.int64),
        ("hypervolume", np.float64),
        ("n_feasible", np.int64),
        ("elapsed_s", np.float64),
    ]
)


def _pandas():
    try:
        import pandas
    except ImportError as e:  # pandas is optional: only to_pandas needs it
        raise ImportError("to_pandas() needs pandas: pip install pandas") from e
    return pandas


@dataclass
class Simulation:
    """One design simulated as `coordinator simulate` does: the same names and bits as its JSON.

    `trace` (with `trace=True`) maps `t_s` and every output channel to a numpy array."""

    objectives: Dict[str, float]
    constraints: Dict[str, float]
    metrics: Dict[str, float]
    trace: Optional[Dict[str, np.ndarray]] = None

    @property
    def feasible(self) -> bool:
        return all(v <= 0.0 for v in self.constraints.values())

    def to_pandas(self):
        """The time histories as a DataFrame indexed by `t_s` (needs `trace=True`)."""
        if self.trace is None:
            raise ValueError("this simulation has no trace: call simulate(..., trace=True)")
        frame = _pandas().DataFrame({k: v for k, v in self.trace.items() if k != "t_s"})
        frame.index = _pandas().Index(self.trace["t_s"], name="t_s")
        return frame


@dataclass
class OptimizeResult:
    """An optimisation's final front (non-dominated feasible designs), history and chosen design.

    `X`, `F`, `G` are (n x n_var), (n x n_obj), (n x n_con) arrays in the order of
    `variable_names`, `objective_names`, `constraint_names` (the rows of `front.csv`);
    `history` is a structured array with one row per generation."""

    problem: str
    X: np.ndarray
    F: np.ndarray
    G: np.ndarray
    variable_names: List[str]
    objective_names: List[str]
    constraint_names: List[str]
    history: np.ndarray
    chosen: Optional[dict]
    interrupted: bool
    seed: int
    pop_size: int
    generations: int
    evaluations: int
    failed_evaluations: Dict[str, int] = field(default_factory=dict)
    directory: Optional[Path] = None

    @property
    def hypervolume(self) -> float:
        """The last generation's hypervolume (normalised objectives, reference 1.1)."""
        return float(self.history["hypervolume"][-1]) if len(self.history) else 0.0

    def to_pandas(self, part: str = "front"):
        """The front (`part="front"`: variables, objectives and constraints by name) or the
        history (`part="history"`) as a DataFrame."""
        pandas = _pandas()
        if part == "front":
            columns = {}
            for names, values in ((self.variable_names, self.X), (self.objective_names, self.F),
                                  (self.constraint_names, self.G)):
                for j, name in enumerate(names):
                    columns[name] = values[:, j]
            return pandas.DataFrame(columns)
        if part == "history":
            return pandas.DataFrame(self.history).set_index("generation")
        raise ValueError(f"part must be 'front' or 'history', got {part!r}")

    def __repr__(self) -> str:
        state = "interrupted" if self.interrupted else "finished"
        return (f"OptimizeResult({self.problem}, {len(self.X)} designs on the front, "
                f"{self.evaluations} evaluations, hv {self.hypervolume:.5f}, {state})")


def _front_arrays(document: dict):
    names = (document["variables"], document["objectives"], document["constraints"])
    keys = ("variables", "objectives", "constraints")
    arrays = []
    for key, wanted in zip(keys, names):
        rows = []
        for design in document["front"]:
            values = design[key]
            if sorted(values) != sorted(wanted):
                raise ValueError(f"front.json: a design's {key} are {list(values)}, the front names {wanted}")
            rows.append([float(values[n]) for n in wanted])
        arrays.append(np.array(rows, dtype=np.float64).reshape(len(rows), len(wanted)))
    return arrays


def _history(path: Path) -> np.ndarray:
    with path.open(newline="") as f:
        rows = [
            (int(r["generation"]), int(r["evaluations"]), float(r["hypervolume"]), int(r["n_feasible"]),
             float(r["elapsed_s"]))
            for r in csv.DictReader(f)
        ]
    return np.array(rows, dtype=HISTORY_DTYPE)


def load_run(directory: Path) -> OptimizeResult:
    """One run's folder: `front.json`, `history.csv` and (when the report was written) `chosen.json`."""
    document = json.loads((directory / "front.json").read_text())
    X, F, G = _front_arrays(document)
    chosen_path = directory / "chosen.json"
    return OptimizeResult(
        problem=document["problem"],
        X=X,
        F=F,
        G=G,
        variable_names=list(document["variables"]),
        objective_names=list(document["objectives"]),
        constraint_names=list(document["constraints"]),
        history=_history(directory / "history.csv"),
        chosen=json.loads(chosen_path.read_text()) if chosen_path.exists() else None,
        interrupted=bool(document["stopped_early"]),
        seed=int(document["seed"]),
        pop_size=int(document["pop_size"]),
        generations=int(document["generations"]),
        evaluations=int(document["evaluations"]),
        failed_evaluations=dict(document.get("failed_evaluations") or {}),
        directory=directory,
    )


def load(directory) -> "OptimizeResult | Dict[str, OptimizeResult]":
    """Reads a `coordinator run --out DIR` folder: one run's result, or (a study of several
    suspensions, each in its own sub-folder) a dict of them by sub-folder name (`passive`, ...)."""
    directory = Path(directory)
    if (directory / "front.json").exists():
        return load_run(directory)
    runs = {
        sub.name: load_run(sub)
        for sub in sorted(p for p in directory.iterdir() if (p / "front.json").exists())
    } if directory.is_dir() else {}
    if not runs:
        raise ValueError(f"{directory} holds no run: no front.json in it or in a sub-folder")
    return runs
