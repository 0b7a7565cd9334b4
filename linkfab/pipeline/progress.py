"""Progress and timing of the pipeline's stages: a tqdm bar on stderr (only on a
terminal, or when asked) and the wall time of every stage."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from linkfab.errors import stage


class Progress:
    """A progress bar over `total` steps on stderr (tqdm), or nothing when disabled."""

    def __init__(self, label: str, total: int, enabled: bool):
        self.label, self.total, self.enabled, self.done = label, total, enabled, 0
        self._bar: Any = None

    @staticmethod
    def make(flag: bool | None, label: str, total: int) -> Progress:
        """Enabled when `flag` says so; with None, when stderr is a terminal."""
        enabled = sys.stderr.isatty() if flag is None else bool(flag)
        return Progress(label, total, enabled)

    @property
    def shown(self) -> bool:
        return self._bar is not None

    def update(self, done: int, what: str = "") -> None:
        self.done = done
        if not self.enabled:
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=self.label, file=sys.stderr, leave=False,
                             dynamic_ncols=True, bar_format="{desc} {bar} {n_fmt}/{total_fmt} "
                             "{unit}")
        self._bar.n = min(done, self.total)
        self._bar.unit = what  # the stage now running, after the count
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class Timer:
    """Runs stages (each as `errors.stage`, so a dependency's failure is named), records
    their wall time, advances the progress bar."""

    def __init__(self, progress: Progress):
        self.progress = progress
        self.times: dict[str, float] = {}

    def __call__(self, name: str, fn: Callable[[], Any]) -> Any:
        self.progress.update(len(self.times), name)
        t0 = time.perf_counter()
        try:
            with stage(name):
                return fn()
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0
            self.progress.update(len(self.times), name)


def quiet() -> Timer:
    """A Timer without a progress bar."""
    return Timer(Progress("", 0, False))


def timings_text(timings: dict[str, float]) -> str:
    """Stage times as aligned lines, with the total."""
    w = max([len(k) for k in timings] + [5])
    lines = [f"  {k:<{w}}  {v:7.3f} s" for k, v in timings.items()]
    lines.append(f"  {'total':<{w}}  {sum(timings.values()):7.3f} s")
    return "\n".join(lines)
