"""A Python function served over the bus: `python -m suspension_opt.worker module:function ...`.

    python -m suspension_opt.worker examples/quarter_car/model_fn.py:quarter_car \\
        --variables k=10000:40000,c=500:4000 --objectives comfort,travel --constraints grip \\
        --connect tcp/127.0.0.1:7447

The function is found as `module:function` (a module on the path, or a file `path/to/file.py`)
and called as `fn(X) -> (F, G)` on a 2-D array of designs (`--no-batch`: `fn(x) -> (f, g)` on one
design). The model is registered as `--name` (default: the function's name): the worker serves
runs of `--problem external:NAME` with the same variable, objective and constraint names, through
the Rust worker's own loop (`suspension_opt.serve`). Ctrl-C or SIGTERM stops it (exit 0); bad
arguments exit 2 naming the problem.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import signal
import sys
from pathlib import Path

from . import _model, _serve_model


def _function(parser: argparse.ArgumentParser, target: str):
    module_name, sep, attribute = target.rpartition(":")
    if not sep or not module_name or not attribute:
        parser.error(f"{target!r} is not module:function (or path/to/file.py:function)")
    try:
        if module_name.endswith(".py") or "/" in module_name:
            path = Path(module_name)
            if not path.is_file():
                parser.error(f"{target}: no file {path}")
            spec = importlib.util.spec_from_file_location(path.stem, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules.setdefault(path.stem, module)
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except SystemExit:
        raise
    except Exception as e:  # noqa: BLE001 (anything the module raises is the user's to see)
        parser.error(f"{target}: cannot import {module_name}: {type(e).__name__}: {e}")
    fn = module
    for part in attribute.split("."):
        if not hasattr(fn, part):
            parser.error(f"{target}: {module_name} has no {attribute!r}")
        fn = getattr(fn, part)
    if not callable(fn):
        parser.error(f"{target}: {attribute} is not callable (a {type(fn).__name__})")
    return fn


def _variables(parser: argparse.ArgumentParser, text: str):
    """`a=0:1,b=-2:2` (or names alone, `a,b`: the run's bounds are used)."""
    items = []
    for item in (i.strip() for i in text.split(",")):
        name, sep, bounds = item.partition("=")
        if not sep:
            items.append(name)
            continue
        lower, colon, upper = bounds.partition(":")
        try:
            if not colon:
                raise ValueError
            items.append((name.strip(), float(lower), float(upper)))
        except ValueError:
            parser.error(f"--variables: {item!r} is not name=lower:upper (e.g. a=0:1) or a name alone")
    return items


def _names(text: str | None):
    if text is None or text.strip() == "none":
        return []
    return [n.strip() for n in text.split(",")]


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m suspension_opt.worker",
                                description="Serves a Python function over the bus as a model of external problems.")
    p.add_argument("function", help="module:function or path/to/file.py:function")
    p.add_argument("--variables", required=True, help="a=0:1,b=-2:2 (or names alone: the run's bounds)")
    p.add_argument("--objectives", required=True, help="f1,f2")
    p.add_argument("--constraints", default=None, help="g1,g2 (default: none)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="the router, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="a Zenoh configuration file (TLS, user/password)")
    p.add_argument("--no-batch", action="store_true", help="call fn(x) once per design instead of fn(X) per lease")
    p.add_argument("--name", default=None, help="the model's name (default: the function's)")
    p.add_argument("--worker-name", default=None, help="this worker's name in logs")
    p.add_argument("--threads", type=_positive, default=None, help="calls at once (default 1)")
    p.add_argument("--once", action="store_true", help="exit when the run served ends")
    p.add_argument("--run", default=None, help="serve only this run id")
    return p


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if not args.connect and args.zenoh_config is None:
        p.error("give --connect tcp/HOST:7447 (or a --zenoh-config naming a router)")
    fn = _function(p, args.function)
    try:
        model = _model(args.name, fn, _variables(p, args.variables), _names(args.objectives),
                       _names(args.constraints), not args.no_batch, need_bounds=False)
    except ValueError as e:
        p.error(str(e))

    def terminate(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    try:
        _serve_model(model, connect=args.connect, zenoh_config=args.zenoh_config, threads=args.threads,
                     once=args.once, run=args.run, worker_name=args.worker_name)
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
        return 0
    except (RuntimeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
