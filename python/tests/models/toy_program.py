#!/usr/bin/env python3
"""The toy problem of test_serve.py as an external program (plain python3): params.json in,
results.json out, per candidate or with --batch. The same arithmetic as toy_model.py."""
import json
import os
import time


def score(v):
    a, b = v["a"], v["b"]
    return {"objectives": {"f1": a, "f2": (1 + b * b) / (a + 0.1)}, "constraints": {"g1": 0.2 - a - b * b * 0.5}}


params = json.load(open("params.json"))
if "candidates" in params:
    out = {"results": [score(c["variables"]) for c in params["candidates"]]}
else:
    out = score(params["variables"])
json.dump(out, open("results.json", "w"))
time.sleep(float(os.environ.get("TOY_SLEEP_S", "0")) * len(out.get("results", [out])))  # a longer run
if os.environ.get("TOY_CALLS"):  # who served (test_serve.py)
    with open(os.environ["TOY_CALLS"], "a") as f:
        f.write(f"{len(out.get('results', [out]))}\n")
