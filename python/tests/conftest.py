"""What the tests share: the project's binaries (`coordinator`, `worker`), zenohd, and running them."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]

# A shell that starts the suite in the background (`python/ci.sh &`) has it ignore SIGINT, and
# Python then installs no KeyboardInterrupt handler, in this process or in the workers it starts:
# the Ctrl-C tests need both to take SIGINT as a user's Ctrl-C.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _binaries() -> Path:
    """The directory of `coordinator` and `worker`: $SUSPENSION_BIN, else the release build in
    $CARGO_TARGET_DIR (built here when missing, as `python/ci.sh` does)."""
    if os.environ.get("SUSPENSION_BIN"):
        return Path(os.environ["SUSPENSION_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    release = target / "release"
    if not ((release / "coordinator").exists() and (release / "worker").exists()):
        subprocess.run(["cargo", "build", "--release", "--bin", "coordinator", "--bin", "worker"], cwd=REPO,
                       check=True, env={**os.environ, "CARGO_TARGET_DIR": str(target)})
    return release


@pytest.fixture(scope="session")
def bin_dir() -> Path:
    return _binaries()


@pytest.fixture(scope="session")
def coordinator(bin_dir):
    """Runs `coordinator ARGS...`, returning its stdout; a failure shows its stderr."""

    def run(*args, cwd=None):
        done = subprocess.run([str(bin_dir / "coordinator"), *map(str, args)], capture_output=True, text=True,
                              cwd=cwd, timeout=600)
        assert done.returncode == 0, f"coordinator {' '.join(map(str, args))} failed:\n{done.stderr}"
        return done.stdout

    return run


@pytest.fixture(scope="session")
def cli_simulate(coordinator):
    """`coordinator simulate`'s JSON for a kind, a design dict and extra flags."""

    def run(kind, design, *flags):
        text = ",".join(f"{k}={v!r}" for k, v in design.items())
        return json.loads(coordinator("simulate", "--suspension", kind, "--design", text, *flags))

    return run


@pytest.fixture(scope="session")
def zenohd() -> Path:
    if os.environ.get("ZENOHD"):
        return Path(os.environ["ZENOHD"])
    done = subprocess.run(["bash", str(REPO / "deploy/zenoh/install-zenohd.sh")], capture_output=True, text=True,
                          check=True)
    return Path(done.stdout.strip())


def installed_zenohd():
    """zenohd from $ZENOHD, or where deploy/zenoh/install-zenohd.sh installed it; None if neither
    (the script is only asked, never made to build it: ZENOHD_INSTALL=no)."""
    if os.environ.get("ZENOHD"):
        return Path(os.environ["ZENOHD"])
    done = subprocess.run(["bash", str(REPO / "deploy/zenoh/install-zenohd.sh")], capture_output=True, text=True,
                          env={**os.environ, "ZENOHD_INSTALL": "no"})
    return Path(done.stdout.strip()) if done.returncode == 0 else None


@contextmanager
def router(bin_dir: Path, log):
    """A router on a free loopback port for the duration: zenohd where installed, else the built-in
    one (`coordinator router`), as the Rust router tests do. Yields its endpoint."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    zenohd = installed_zenohd()
    if zenohd is not None:
        command = [str(zenohd), "--no-multicast-scouting", "--cfg", f'listen/endpoints:["{endpoint}"]', "--cfg",
                   "plugins_loading/enabled:false"]
    else:
        command = [str(bin_dir / "coordinator"), "router", "--listen", endpoint]
    process = subprocess.Popen(command, stdout=log, stderr=log)
    try:
        wait_for_port(port, process, command[0])
        yield endpoint
    finally:
        process.terminate()
        process.wait(timeout=30)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, process: subprocess.Popen, what: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            assert process.poll() is None, f"{what} exited with {process.returncode}"
            assert time.monotonic() < deadline, f"{what} did not listen on port {port}"
            time.sleep(0.05)


def mid_design(kind: str, layout: str = "symmetric", at: float = 0.5) -> dict:
    import suspension_opt as so

    return {name: lo + at * (hi - lo) for name, lo, hi in so.design_space(kind, layout)}


def random_designs(kind: str, n: int, seed: int) -> np.ndarray:
    import suspension_opt as so

    space = so.design_space(kind)
    lo = np.array([v[1] for v in space])
    hi = np.array([v[2] for v in space])
    return lo + np.random.default_rng(seed).random((n, len(space))) * (hi - lo)
