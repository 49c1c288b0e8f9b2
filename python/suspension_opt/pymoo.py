"""The suspension problem as a pymoo `Problem` (pymoo is optional: only this module imports it).

    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    from suspension_opt.pymoo import SuspensionProblem

    res = minimize(SuspensionProblem("passive"), NSGA2(pop_size=100), ("n_gen", 250), seed=1)

`_evaluate` is vectorised: a generation's designs go to `suspension_opt.evaluate` in one call, on
every core with the GIL released; the two constraints (tyre deflection, suspension travel, as
`value - limit`) are pymoo's `G` (<= 0 feasible)."""

from __future__ import annotations

import numpy as np
from pymoo.core.problem import Problem

from . import _native, _scenario, evaluate


class SuspensionProblem(Problem):
    """`kind` is `passive`, `active` or `semi-active`; `scenario` takes `simulate`'s keywords
    (`road`, `speed_mps`, `t_end_s`, `dt_s`, `integrator`, `vehicle`, `layout`) and `threads`."""

    def __init__(self, kind: str = "passive", *, threads=None, **scenario):
        allowed = {"road", "speed_mps", "t_end_s", "dt_s", "integrator", "vehicle", "layout"}
        unknown = set(scenario) - allowed
        if unknown:
            raise TypeError(f"SuspensionProblem() got unexpected keyword argument(s): {', '.join(sorted(unknown))}")
        native = _scenario(*(scenario.get(k) for k in ("road", "speed_mps", "t_end_s", "dt_s", "integrator",
                                                        "vehicle", "layout")))
        names, bounds, objectives, constraints = _native.describe(kind, **native)
        self.kind = kind
        self.scenario = scenario
        self.threads = threads
        self.variable_names = list(names)
        self.objective_names = list(objectives)
        self.constraint_names = list(constraints)
        bounds = np.array(bounds, dtype=np.float64)
        super().__init__(n_var=len(names), n_obj=len(objectives), n_ieq_constr=len(constraints),
                         xl=bounds[:, 0], xu=bounds[:, 1])

    def _evaluate(self, X, out, *args, **kwargs):
        F, G = evaluate(self.kind, X, threads=self.threads, **self.scenario)
        out["F"] = F
        if self.n_ieq_constr:
            out["G"] = G
