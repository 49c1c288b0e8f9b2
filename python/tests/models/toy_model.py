"""The toy problem of test_serve.py as Python functions: the same arithmetic as toy_program.py,
so both give the same bits for a design."""
import os
import time

import numpy as np

NAMES = dict(objectives=["f1", "f2"], constraints=["g1"])


def _record(n):
    """With TOY_CALLS set, one line per call (the designs' count) in that file: who served; with
    TOY_SLEEP_S, that long per design (a run long enough for every worker to take part)."""
    time.sleep(float(os.environ.get("TOY_SLEEP_S", "0")) * n)
    if os.environ.get("TOY_CALLS"):
        with open(os.environ["TOY_CALLS"], "a") as f:
            f.write(f"{n}\n")


def toy(X):
    _record(len(X))
    a, b = X[:, 0], X[:, 1]
    return np.column_stack([a, (1 + b * b) / (a + 0.1)]), (0.2 - a - b * b * 0.5)[:, None]


def toy_one(x):
    _record(1)
    a, b = float(x[0]), float(x[1])
    return [a, (1 + b * b) / (a + 0.1)], [0.2 - a - b * b * 0.5]


def zero(X):
    """No work at all: what the bus costs per evaluation."""
    return np.zeros((len(X), 2)), np.zeros((len(X), 1))


def zero_one(x):
    return (0.0, 0.0), (0.0,)


def sleepy(X):
    """10 ms per design."""
    time.sleep(0.01 * len(X))
    return toy(X)


def sleepy_one(x):
    time.sleep(0.01)
    return toy_one(x)


def flaky_one(x):
    """Raises for a > 0.9, a NaN for b > 1.5, else toy_one."""
    if x[0] > 0.9:
        raise ZeroDivisionError("a is too big")
    if x[1] > 1.5:
        return [float("nan"), 1.0], [0.0]
    return toy_one(x)
