"""Python functions as models: `optimize(problem=Problem(fn))` here, `serve` and
`python -m suspension_opt.worker` on the bus, against `coordinator run` with the same model as an
external program (models/toy_program.py and models/toy_model.py compute the same bits)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import suspension_opt as so
from conftest import REPO, free_port, router

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "models"))
import toy_model  # noqa: E402

PROGRAM = HERE / "models" / "toy_program.py"
MODULE = HERE / "models" / "toy_model.py"
VARIABLES = [("a", 0.0, 1.0), ("b", -2.0, 2.0)]
FLAGS = ["--variables", "a=0:1,b=-2:2", "--objectives", "f1,f2", "--constraints", "g1"]
RUN = dict(pop=16, generations=8, seed=3)
# Where each worker must take part: 50 ms per design, a run of seconds whichever worker is first.
SLOW = {"TOY_SLEEP_S": "0.05"}
RUN_FLAGS = ["--pop", RUN["pop"], "--generations", RUN["generations"], "--seed", RUN["seed"]]


def toy_problem(fn=toy_model.toy, batch=True, **kw):
    return so.Problem(fn, VARIABLES, ["f1", "f2"], ["g1"], batch=batch, name="toy", **kw)


def same_front(a: Path, b: Path):
    assert (a / "front.csv").read_bytes() == (b / "front.csv").read_bytes()
    # history.csv: the same rows but for the wall time.
    strip = lambda p: [line.rsplit(",", 1)[0] for line in p.read_text().splitlines()]  # noqa: E731
    assert strip(a / "history.csv") == strip(b / "history.csv")


@pytest.fixture(scope="module")
def cli_direct(coordinator, tmp_path_factory):
    """`coordinator run --direct` with the toy program as the model: its output folder."""
    out = tmp_path_factory.mktemp("cli")
    coordinator("run", "--direct", "--problem", "external:toy", *FLAGS, "--model", f"toy=python3 {PROGRAM}",
                *RUN_FLAGS, "--out", out, "--quiet", "--no-plots")
    return out


# (a) here

def test_a_problem_gives_the_front_of_coordinator_run_direct_with_the_same_model_as_a_program(cli_direct, tmp_path):
    result = so.optimize(problem=toy_problem(), **RUN, out=tmp_path / "batch", progress=False, plots=False)
    same_front(tmp_path / "batch", cli_direct)
    cli = so.load(cli_direct)
    assert np.array_equal(result.X, cli.X) and np.array_equal(result.F, cli.F) and np.array_equal(result.G, cli.G)
    assert result.problem == "toy" and result.variable_names == ["a", "b"]
    assert result.objective_names == ["f1", "f2"] and result.constraint_names == ["g1"]
    assert result.evaluations == 16 * 8 and not result.failed_evaluations and len(result.X) > 1
    # One design per call, and two threads: the same bits.
    one = so.optimize(problem=toy_problem(toy_model.toy_one, batch=False), **RUN, threads=2, progress=False)
    assert np.array_equal(one.X, cli.X) and np.array_equal(one.F, cli.F)
    # The front's rows score as the function scores them.
    F, G = toy_model.toy(result.X)
    assert np.array_equal(F, result.F) and np.array_equal(G, result.G)


def test_the_front_is_written_with_the_problems_names_and_a_report(tmp_path):
    so.optimize(problem=toy_problem(), pop=8, generations=3, out=tmp_path, progress=False)
    header = (tmp_path / "front.csv").read_text().splitlines()[0]
    assert header.split(",")[:5] == ["a", "b", "f1", "f2", "g1"], header
    assert (tmp_path / "front.svg").exists() and "toy" in (tmp_path / "report.md").read_text()


# (b) on the bus

def python_worker(endpoint, log, *extra, target=f"{MODULE}:toy", variables="a,b", calls=None):
    env = {**os.environ, **SLOW, "TOY_CALLS": str(calls)} if calls else None
    return subprocess.Popen([sys.executable, "-m", "suspension_opt.worker", target, "--variables", variables,
                             "--objectives", "f1,f2", "--constraints", "g1", "--connect", endpoint, "--name", "toy",
                             *extra], stdout=log, stderr=log, cwd=HERE, env=env)


def stop(process, sig=signal.SIGINT, timeout_s=10.0):
    """Signals a process and waits for it: how long it took to exit, and its status."""
    started = time.monotonic()
    process.send_signal(sig)
    code = process.wait(timeout=timeout_s)
    return time.monotonic() - started, code


def test_a_python_worker_and_a_program_worker_on_the_bus_give_the_direct_front(cli_direct, bin_dir, coordinator,
                                                                               tmp_path):
    log = open(tmp_path / "processes.log", "w")
    workers = []
    try:
        with router(bin_dir, log) as endpoint:
            calls = {name: tmp_path / f"{name}.calls" for name in ("batch", "one", "program")}
            workers.append(python_worker(endpoint, log, "--worker-name", "py", calls=calls["batch"]))
            workers.append(python_worker(endpoint, log, "--no-batch", "--worker-name", "py-one",
                                         target=f"{MODULE}:toy_one", calls=calls["one"]))
            workers.append(subprocess.Popen([str(bin_dir / "worker"), "--connect", endpoint, "--threads", "1",
                                             "--name", "program", "--model", f"toy=python3 {PROGRAM}"],
                                            stdout=log, stderr=log,
                                            env={**os.environ, **SLOW, "TOY_CALLS": str(calls["program"])}))
            # Every worker up before the run starts (a Python worker imports numpy first).
            time.sleep(2)
            coordinator("run", "--connect", endpoint, "--wait-for-router-s", 30, "--problem", "external:toy", *FLAGS,
                        *RUN_FLAGS, "--out", tmp_path / "bus", "--quiet", "--no-plots")
            same_front(tmp_path / "bus", cli_direct)
            assert all(w.poll() is None for w in workers), "the workers serve on after the run"
            # Every worker served: each model wrote a line per call.
            served = {name: sum(map(int, p.read_text().split())) if p.exists() else 0 for name, p in calls.items()}
            assert all(served.values()) and sum(served.values()) >= 16 * 8, served
            print(f"designs evaluated per worker: {served}")
            # Ctrl-C stops a Python worker (exit 0); SIGTERM too.
            took, code = stop(workers[0])
            assert code == 0, (tmp_path / "processes.log").read_text()[-3000:]
            print(f"a Python worker exited {took:.3f} s after SIGINT")
            assert stop(workers[1], signal.SIGTERM)[1] == 0
    finally:
        for w in workers:
            if w.poll() is None:
                w.kill()
                w.wait()
        log.close()


def test_serve_answers_ctrl_c_while_it_waits_for_a_router():
    dead = f"tcp/127.0.0.1:{free_port()}"
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            so.serve("toy", toy_model.toy, ["a", "b"], ["f1", "f2"], ["g1"], connect=dead)
    finally:
        timer.cancel()
    took = time.monotonic() - started - 0.5
    print(f"serve answered Ctrl-C {took:.3f} s after it")
    assert took < 5.0


def test_serve_once_returns_when_its_run_ends(cli_direct, bin_dir, coordinator, tmp_path):
    log = open(tmp_path / "processes.log", "w")
    try:
        with router(bin_dir, log) as endpoint:
            done = {}

            def run():
                done["out"] = coordinator("run", "--connect", endpoint, "--wait-for-router-s", 30, "--problem",
                                          "external:toy", *FLAGS, *RUN_FLAGS, "--out", tmp_path / "bus", "--quiet",
                                          "--no-plots")

            runner = threading.Thread(target=run)
            runner.start()
            so.serve("toy", toy_model.toy, ["a", "b"], ["f1", "f2"], ["g1"], connect=endpoint, once=True, threads=2)
            runner.join(timeout=120)
            assert "out" in done
            same_front(tmp_path / "bus", cli_direct)
    finally:
        log.close()


# (c) a function that fails on some designs

def test_raises_nans_and_wrong_shapes_fail_only_their_candidates_and_the_run_completes(tmp_path):
    seen = []

    def flaky(x):
        a, b = float(x[0]), float(x[1])
        seen.append((a, b))
        if a > 0.9:
            raise ZeroDivisionError("a is too big")
        if b > 1.5:
            return [float("nan"), 1.0], [0.0]
        if a < 0.1:
            return [a, 1.0, 2.0], [0.0]
        return toy_model.toy_one(x)

    result = so.optimize(problem=toy_problem(flaky, batch=False), pop=24, generations=10, seed=4, out=tmp_path,
                         progress=False, plots=False)
    assert result.evaluations == 240 and len(seen) == 240 and not result.interrupted
    raised = sum(a > 0.9 for a, b in seen)
    nan = sum(a <= 0.9 and b > 1.5 for a, b in seen)
    shape = sum(a < 0.1 and b <= 1.5 for a, b in seen)
    assert raised and nan and shape, (raised, nan, shape)
    assert result.failed_evaluations == {
        "fn raised ZeroDivisionError: a is too big": raised,
        "the model's f1 is not finite (NaN)": nan,
        "fn returned f of shape (3,), expected (2,)": shape,
    }
    # No failed design is on the front; the rest score as the function scores them.
    assert len(result.X) and all(0.1 <= a <= 0.9 and b <= 1.5 for a, b in result.X)


def test_in_a_batch_a_bad_row_fails_alone_and_a_bad_call_fails_its_rows():
    def rows_nan(X):
        F, G = toy_model.toy(X)
        F[X[:, 1] > 1.0, 1] = np.inf
        return F, G

    X = np.array([[0.5, 0.0], [0.5, 1.5], [0.2, -1.0]])
    F, G, reasons = toy_problem(rows_nan).evaluate(X)
    assert reasons == [None, "the model's f2 is not finite (inf)", None]
    want_F, want_G = toy_model.toy(X)
    assert np.array_equal(F[[0, 2]], want_F[[0, 2]]) and np.isnan(F[1]).all() and np.array_equal(G[0], want_G[0])
    cases = [
        (lambda X: 1 / 0, "fn raised ZeroDivisionError: division by zero"),
        (lambda X: (np.zeros((len(X), 3)), np.zeros((len(X), 1))), "fn returned F of shape (3, 3), expected (3, 2)"),
        (lambda X: np.zeros((len(X), 2)), "fn returned no G; the problem has 1 constraints: return (F, G)"),
        (lambda X: (np.zeros((len(X), 2)), [["x"]] * len(X)), "fn's G is not an array of numbers"),
        (lambda X: (1, 2, 3), "fn returned a tuple of 3"),
    ]
    for fn, reason in cases:
        _, _, reasons = toy_problem(fn).evaluate(X)
        assert len(reasons) == 3 and all(r is not None and r.startswith(reason) for r in reasons), (reason, reasons)
    # Without constraints, F alone (or (F, None)) will do; a column of one objective may be flat.
    flat = so.Problem(lambda X: X[:, 0] * 2, VARIABLES, ["f1"], name="flat")
    F, G, reasons = flat.evaluate(X)
    assert reasons == [None] * 3 and np.array_equal(F[:, 0], X[:, 0] * 2) and G.shape == (3, 0)
    F, _, reasons = so.Problem(lambda X: (X, None), VARIABLES, ["f1", "f2"]).evaluate(X)
    assert reasons == [None] * 3 and np.array_equal(F, X)


def test_a_worker_whose_function_fails_on_some_designs_serves_the_run_to_its_end(bin_dir, coordinator, tmp_path):
    log = open(tmp_path / "processes.log", "w")
    try:
        with router(bin_dir, log) as endpoint:
            worker = python_worker(endpoint, log, "--no-batch", target=f"{MODULE}:flaky_one")
            try:
                coordinator("run", "--connect", endpoint, "--wait-for-router-s", 30, "--problem", "external:toy",
                            *FLAGS, "--pop", 16, "--generations", 5, "--out", tmp_path / "bus", "--quiet",
                            "--no-plots")
                front = json.loads((tmp_path / "bus" / "front.json").read_text())
                assert front["evaluations"] == 80
                failed = front["failed_evaluations"]
                assert failed and set(failed) <= {"fn raised ZeroDivisionError: a is too big",
                                                  "the model's f1 is not finite (NaN)"}, failed
                assert worker.poll() is None
            finally:
                stop(worker)
    finally:
        log.close()


# (d) bad input

@pytest.mark.parametrize("change, message", [
    (dict(variables=[("a", 1.0, 1.0), ("b", -2.0, 2.0)]), r'variable "a": the range 1:1 is empty'),
    (dict(variables=[("a", 0.0, float("inf"))]), r'variable "a": the range 0:inf is empty or not finite'),
    (dict(variables=[("a", 0.0, 1.0), ("a", 0.0, 2.0)]), r'the name "a" is given twice'),
    (dict(objectives=["a", "f2"]), r'the name "a" is given twice'),
    (dict(constraints=["f1"]), r'the name "f1" is given twice'),
    (dict(objectives=["1x"]), r'objective name "1x"'),
    (dict(objectives=[]), "at least one variable and one objective"),
    (dict(variables=["a", "b"]), "variable 'a' has no bounds: a Problem needs"),
    (dict(variables=[("a", 0.0)]), r"\('a', 0.0\) is neither"),
    (dict(variables=[("a", "x", 1.0)]), "variable 'a': lower must be a number"),
    (dict(variables="a=0:1"), "variables must be a list of names"),
    (dict(fn=3), "fn is not callable: got int 3"),
    (dict(fn="toy"), "fn is not callable: got str 'toy'"),
    (dict(name="a/b"), r'model name "a/b"'),
])
def test_bad_problems_are_refused_naming_the_value(change, message):
    args = dict(fn=toy_model.toy, variables=VARIABLES, objectives=["f1", "f2"], constraints=["g1"], name="toy")
    args.update(change)
    with pytest.raises(ValueError, match=message):
        so.Problem(args.pop("fn"), **args)


def test_serve_and_optimize_refuse_what_they_cannot_do():
    with pytest.raises(ValueError, match=r'the name "a" is given twice'):
        so.serve("toy", toy_model.toy, ["a", "a"], ["f1"], connect="tcp/127.0.0.1:1")
    with pytest.raises(ValueError, match="fn is not callable"):
        so.serve("toy", None, ["a"], ["f1"], connect="tcp/127.0.0.1:1")
    with pytest.raises(ValueError, match="serve needs a router"):
        so.serve("toy", toy_model.toy, ["a", "b"], ["f1", "f2"], ["g1"])
    with pytest.raises(ValueError, match="threads must be a whole number"):
        so.serve("toy", toy_model.toy, ["a", "b"], ["f1", "f2"], ["g1"], connect="tcp/127.0.0.1:1", threads=0)
    with pytest.raises(ValueError, match="is evaluated in this process"):
        so.optimize(problem=toy_problem(), pop=8, generations=2, connect="tcp/127.0.0.1:1", progress=False)
    with pytest.raises(ValueError, match="kind is for the suspension"):
        so.optimize(problem=toy_problem(), kind="passive", progress=False)
    with pytest.raises(ValueError, match="problem must be a name"):
        so.optimize(problem=42, progress=False)


@pytest.mark.parametrize("args, message", [
    ([f"{MODULE}:toy", "--variables", "a=1:0,b", "--objectives", "f1,f2"], 'variable "a": the range 1:0 is empty'),
    ([f"{MODULE}:toy", "--variables", "a=x:1", "--objectives", "f1"], "--variables: 'a=x:1' is not name=lower:upper"),
    ([f"{MODULE}:toy", "--variables", "a,a", "--objectives", "f1"], 'the name "a" is given twice'),
    ([f"{MODULE}:nothing", "--variables", "a", "--objectives", "f1"], "has no 'nothing'"),
    ([f"{MODULE}:NAMES", "--variables", "a", "--objectives", "f1"], "NAMES is not callable"),
    (["no_such_module_here:f", "--variables", "a", "--objectives", "f1"], "cannot import no_such_module_here"),
    (["toy", "--variables", "a", "--objectives", "f1"], "'toy' is not module:function"),
    ([f"{MODULE}:toy", "--variables", "a", "--objectives", "f1", "--threads", "0"], "'0' is not a whole number"),
    ([f"{MODULE}:toy", "--objectives", "f1"], "the following arguments are required: --variables"),
])
def test_the_worker_command_refuses_bad_arguments_naming_them(args, message):
    done = subprocess.run([sys.executable, "-m", "suspension_opt.worker", *args, "--connect",
                           "tcp/127.0.0.1:1"], capture_output=True, text=True, timeout=60, cwd=HERE)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr, done.stderr


def test_the_quarter_car_function_gives_the_bits_of_the_program(tmp_path):
    sys.path.insert(0, str(REPO / "examples" / "quarter_car"))
    import model_fn

    X = np.array([[10000.0, 500.0], [25000.5, 1234.25], [40000.0, 4000.0], [13333.0, 2717.0]])
    F, G = model_fn.quarter_car(X)
    params = {"candidates": [{"variables": {"k": k, "c": c}} for k, c in X]}
    (tmp_path / "params.json").write_text(json.dumps(params))
    subprocess.run(["python3", str(REPO / "examples" / "quarter_car" / "model.py")], cwd=tmp_path, check=True,
                   timeout=120)
    results = json.loads((tmp_path / "results.json").read_text())["results"]
    assert F.tolist() == [[r["objectives"]["comfort"], r["objectives"]["travel"]] for r in results]
    assert G[:, 0].tolist() == [r["constraints"]["grip"] for r in results]
