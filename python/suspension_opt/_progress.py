"""Progress of `optimize`: a tqdm bar (in a terminal or Jupyter) when tqdm is installed, plain lines
on stderr otherwise (about ten per run, as the CLI prints them), nothing with `progress=False`."""

from __future__ import annotations

import sys


class _Lines:
    def generation(self, p: dict) -> None:
        n = p["generations"]
        every = max(n // 10, 1)
        g = p["generation"]
        if g == 1 or g == n or g % every == 0:
            rate = p["evaluations"] / max(p["elapsed_s"], 1e-9)
            print(f"{p['label']}: gen {g:>5}/{n} | evals {p['evaluations']} | {rate:.0f} evals/s | "
                  f"hv {p['hypervolume']:.5f} | feasible {p['n_feasible']}", file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


class _Bar:
    def __init__(self, tqdm):
        self.tqdm = tqdm
        self.bars = {}

    def generation(self, p: dict) -> None:
        bar = self.bars.get(p["label"])
        if bar is None:
            bar = self.bars[p["label"]] = self.tqdm(total=p["generations"], desc=p["label"], unit="gen")
        bar.update(p["generation"] - bar.n)
        rate = p["evaluations"] / max(p["elapsed_s"], 1e-9)
        bar.set_postfix_str(f"evals {p['evaluations']} | {rate:.0f}/s | hv {p['hypervolume']:.5f} | "
                            f"feasible {p['n_feasible']}", refresh=False)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def make(progress: bool):
    """The progress sink for `optimize`'s events, or None."""
    if not progress:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return _Lines()
    return _Bar(tqdm)


def events(sink):
    """The callback `_native.optimize` calls: `("generation", dict)` and `("stopping", None)`."""

    def on_event(name, payload):
        if name == "stopping":
            print("suspension_opt: stopping after the current generation (Ctrl-C again to abandon it)",
                  file=sys.stderr, flush=True)
        elif sink is not None:
            sink.generation(payload)

    return on_event
