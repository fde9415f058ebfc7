"""Overall progress of a job made of named stages (``reproduce``): one tqdm bar on stderr
weighted by each stage's estimated cost, plus a line per stage with the elapsed time and an
estimate of the time left. Stages advance as their maps finish points (``advance``)."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m}:{s:02d}" if m < 60 else f"{m // 60}:{m % 60:02d}:{s:02d}"


class StageProgress:
    """``stages``: label -> estimated cost (any unit: only ratios matter). ``bar``: show the tqdm
    bar (the stage lines are always written, to ``stream``)."""

    def __init__(self, stages: dict[str, float], bar: bool = True, stream=None):
        from tqdm import tqdm

        self.weights = {k: max(float(w), 0.0) for k, w in stages.items()}
        self.total = sum(self.weights.values()) or 1.0
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0.0
        self.t0 = time.perf_counter()
        self._left = 0.0
        self.bar = tqdm(total=self.total, desc="reproduce", position=0, disable=not bar, file=self.stream,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")

    def estimate(self) -> str:
        """'elapsed m:ss, about m:ss left' (no estimate before the first finished work)."""
        elapsed = time.perf_counter() - self.t0
        text = f"elapsed {_clock(elapsed)}"
        if self.done > 0 and elapsed > 0:
            text += f", about {_clock(elapsed * (self.total - self.done) / self.done)} left (estimate)"
        return text

    @contextmanager
    def stage(self, label: str):
        """Run one stage: announce it, and count its whole weight as done at the end."""
        names = list(self.weights)
        k = names.index(label) + 1 if label in self.weights else len(names)
        self._left = self.weights.get(label, 0.0)
        line = f"[{k}/{len(names)}] {label} ({self.estimate()})"
        if self.bar.disable:
            print(line, file=self.stream, flush=True)
        else:
            self.bar.write(line, file=self.stream)
        self.bar.set_description(f"reproduce, stage {k}/{len(names)}", refresh=True)
        try:
            yield self
        finally:
            self.advance(self._left)

    def advance(self, amount: float) -> None:
        """Count ``amount`` (at most what the current stage has left) as done."""
        amount = min(max(amount, 0.0), self._left)
        self._left -= amount
        self.done += amount
        self.bar.update(amount)

    def close(self, finished: bool = True) -> None:
        """End the bar; say 'done in m:ss', or 'stopped after m:ss' when not ``finished``
        (interrupted, or a stage failed)."""
        self.bar.close()
        took = _clock(time.perf_counter() - self.t0)
        line = f"done in {took}" if finished else f"stopped after {took}"
        print(line, file=self.stream, flush=True)
