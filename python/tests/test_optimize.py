"""optimize against `coordinator run`: byte-identical fronts directly, in-process and through a
zenohd router with a worker process; load() of a CLI folder; progress; Ctrl-C."""

import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

import suspension_opt as so
from conftest import free_port, wait_for_port

RUN = dict(kind="semi-active", pop=24, generations=12, seed=5)


@pytest.fixture(scope="module")
def cli_run(coordinator, tmp_path_factory):
    """`coordinator run --direct` with RUN's settings: its output folder."""
    out = tmp_path_factory.mktemp("cli")
    coordinator("run", "--problem", "suspension", "--suspension", RUN["kind"], "--pop", RUN["pop"],
                "--generations", RUN["generations"], "--seed", RUN["seed"], "--direct", "--out", out, "--quiet",
                "--no-plots")
    return out


def same_files(a, b):
    for name in ("front.csv", "chosen.json", "response.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # history.csv: the same rows but for the wall time.
    strip = lambda p: [line.rsplit(",", 1)[0] for line in p.read_text().splitlines()]  # noqa: E731
    assert strip(a / "history.csv") == strip(b / "history.csv")


def test_direct_optimize_writes_the_front_of_coordinator_run(cli_run, tmp_path):
    result = so.optimize(**RUN, out=tmp_path, progress=False, plots=False)
    same_files(tmp_path, cli_run)
    cli = so.load(cli_run)
    assert np.array_equal(result.X, cli.X) and np.array_equal(result.F, cli.F) and np.array_equal(result.G, cli.G)
    assert result.variable_names == [v[0] for v in so.design_space(RUN["kind"])]
    assert result.objective_names == ["max_seat_acc", "max_roll"]
    assert result.constraint_names == ["tyre_deflection", "suspension_travel"]
    assert not result.interrupted and result.generations == 12 and result.evaluations == 24 * 12
    assert list(result.history["generation"]) == list(range(1, 13))
    assert result.chosen["variables"] and result.chosen["pick"] == "knee"
    # The front's rows score as evaluate scores them.
    F, G = so.evaluate(RUN["kind"], result.X)
    assert np.array_equal(F, result.F) and np.array_equal(G, result.G)


def test_a_front_in_memory_equals_the_written_one_and_reads_as_dataframes(cli_run):
    result = so.optimize(**RUN, progress=False)
    assert result.directory is None
    cli = so.load(cli_run)
    assert np.array_equal(result.X, cli.X) and np.array_equal(result.F, cli.F)
    front = result.to_pandas()
    assert list(front.columns) == result.variable_names + result.objective_names + result.constraint_names
    assert np.array_equal(front[result.objective_names].to_numpy(), result.F)
    history = result.to_pandas("history")
    assert history.index.name == "generation" and list(history["evaluations"]) == [24 * g for g in range(1, 13)]
    assert result.hypervolume == history["hypervolume"].iloc[-1] > 0


def test_in_process_optimize_writes_the_same_front(cli_run, tmp_path):
    so.optimize(**RUN, mode="in-process", out=tmp_path, progress=False, plots=False)
    same_files(tmp_path, cli_run)


def test_optimize_through_a_zenohd_router_and_a_worker_process_writes_the_same_front(
        cli_run, bin_dir, zenohd, tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log = open(tmp_path / "processes.log", "w")
    router = subprocess.Popen([str(zenohd), "--no-multicast-scouting", "--cfg", f'listen/endpoints:["{endpoint}"]',
                               "--cfg", "plugins_loading/enabled:false"], stdout=log, stderr=log)
    worker = None
    try:
        wait_for_port(port, router, "zenohd")
        worker = subprocess.Popen([str(bin_dir / "worker"), "--connect", endpoint, "--threads", "1"],
                                  stdout=log, stderr=log)
        result = so.optimize(**RUN, connect=endpoint, out=tmp_path / "out", progress=False, plots=False)
        same_files(tmp_path / "out", cli_run)
        assert not result.interrupted
        assert worker.poll() is None, "the worker serves on after the run"
    finally:
        for p in (worker, router):
            if p is not None:
                p.terminate()
                p.wait(timeout=30)
        log.close()


def test_load_reads_a_study_of_three_kinds_as_a_dict(coordinator, tmp_path):
    coordinator("run", "--suspension", "all", "--pop", 8, "--generations", 3, "--direct", "--out", tmp_path,
                "--quiet", "--no-plots")
    runs = so.load(tmp_path)
    assert sorted(runs) == sorted(so.KINDS)
    py = so.optimize(kind="all", pop=8, generations=3, progress=False)
    for kind in so.KINDS:
        assert np.array_equal(runs[kind].X, py[kind].X), kind
        assert runs[kind].problem == f"suspension-{kind}"
    with pytest.raises(ValueError, match="holds no run"):
        so.load(tmp_path / "passive" / "missing")


def test_benchmarks_run_too_and_match_the_cli(coordinator, tmp_path):
    coordinator("run", "--problem", "zdt1", "--pop", 20, "--generations", 10, "--seed", 2, "--direct", "--out",
                tmp_path, "--quiet", "--no-plots")
    result = so.optimize("zdt1", pop=20, generations=10, seed=2, progress=False)
    assert np.array_equal(result.F, so.load(tmp_path).F) and result.problem == "zdt1"


def test_progress_shows_lines_or_a_bar_and_nothing_when_off(capfd, monkeypatch):
    so.optimize(kind="passive", pop=8, generations=3, progress=False)
    assert capfd.readouterr().err == ""
    so.optimize(kind="passive", pop=8, generations=3, progress=True)
    err = capfd.readouterr().err
    assert "passive" in err and "3/3" in err
    # Without tqdm: plain lines.
    import builtins

    real_import = builtins.__import__

    def no_tqdm(name, *args, **kwargs):
        if name.startswith("tqdm"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tqdm)
    so.optimize(kind="passive", pop=8, generations=3, progress=True)
    lines = capfd.readouterr().err.splitlines()
    assert lines[0].startswith("passive: gen     1/3 | evals 8 |") and lines[-1].startswith("passive: gen     3/3")


def _interrupt_after(seconds):
    timer = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    return timer


def test_ctrl_c_stops_optimize_after_the_current_generation_with_its_front(tmp_path):
    timer = _interrupt_after(1.0)
    try:
        result = so.optimize(kind="passive", pop=40, generations=100_000, seed=3, out=tmp_path, progress=False,
                             plots=False)
    finally:
        timer.cancel()
    assert result.interrupted
    assert 1 < result.generations < 100_000
    # The history holds the generations that survived; the front is the last one's.
    assert len(result.X) > 0 and result.history["evaluations"][-1] == result.evaluations == 40 * len(result.history)
    # What it wrote says so too, and reads back the same.
    again = so.load(tmp_path)
    assert again.interrupted and np.array_equal(again.X, result.X)


def test_ctrl_c_interrupts_a_long_evaluate():
    X = np.tile(np.array([[21500.0, 1250.0, 25000.0, 1250.0, 100000.0, 2250.0, 0.35, 0.45]]), (400_000, 1))
    timer = _interrupt_after(0.5)
    started = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            so.evaluate("passive", X)
    finally:
        timer.cancel()
    # Measured, not asserted (timed assertions belong in bench.py): printed with -s.
    print(f"evaluate answered Ctrl-C {time.monotonic() - started - 0.5:.3f} s after it")
