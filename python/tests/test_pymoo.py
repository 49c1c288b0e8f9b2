"""pymoo's NSGA-II on SuspensionProblem against the project's own, at the same budget."""

import json

import numpy as np
import pytest

import suspension_opt as so

pymoo = pytest.importorskip("pymoo", reason="pymoo is an optional dependency; python/ci.sh installs it")
from pymoo.algorithms.moo.nsga2 import NSGA2  # noqa: E402
from pymoo.optimize import minimize  # noqa: E402

from suspension_opt.pymoo import SuspensionProblem  # noqa: E402


def hypervolume_2d(front, ideal, nadir, reference=1.1):
    """The area dominated by `front` (normalised by ideal and nadir) up to `reference`."""
    f = (np.asarray(front, dtype=float) - ideal) / (np.asarray(nadir) - ideal)
    f = f[np.all(f < reference, axis=1)]
    f = f[np.lexsort((f[:, 1], f[:, 0]))]
    area, best = 0.0, reference
    for x, y in f:
        if y < best:
            area += (reference - x) * (best - y)
            best = y
    return area


def test_the_problem_is_what_evaluate_scores():
    problem = SuspensionProblem("active", road="R3")
    assert problem.n_var == 10 and problem.n_obj == 2 and problem.n_ieq_constr == 2
    space = so.design_space("active")
    assert problem.xl.tolist() == [v[1] for v in space] and problem.xu.tolist() == [v[2] for v in space]
    X = problem.xl + np.random.default_rng(4).random((13, 10)) * (problem.xu - problem.xl)
    out = problem.evaluate(X, return_as_dictionary=True)
    F, G = so.evaluate("active", X, road="R3")
    assert np.array_equal(out["F"], F) and np.array_equal(out["G"], G)
    with pytest.raises(TypeError, match="roads"):
        SuspensionProblem("active", roads="R3")


def test_pymoo_nsga2_reaches_our_hypervolume_within_one_percent_at_the_same_budget(tmp_path):
    res = minimize(SuspensionProblem("passive"), NSGA2(pop_size=100), ("n_gen", 250), seed=1)
    ours = so.optimize(kind="passive", pop=100, generations=250, seed=1, out=tmp_path, progress=False, plots=False)
    norm = json.loads((tmp_path / "front.json").read_text())["hypervolume_normalisation"]
    ideal, nadir = np.array(norm["ideal"]), np.array(norm["nadir"])
    # Our own hypervolume, recomputed here, is the one the run recorded.
    assert hypervolume_2d(ours.F, ideal, nadir) == pytest.approx(ours.hypervolume, rel=1e-12)
    feasible = res.F[np.all(res.G <= 0, axis=1)]
    theirs = hypervolume_2d(feasible, ideal, nadir)
    print(f"hypervolume: ours {ours.hypervolume:.6f}, pymoo {theirs:.6f}")
    assert theirs == pytest.approx(ours.hypervolume, rel=0.01)
