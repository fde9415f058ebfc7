"""Coexisting attractors at one point: run several initial conditions, group what they reach.

A nonlinear gear can have more than one stable response at one (V, Fz): e.g. coulomb9 and
nonlinear9 at V = 30 m/s, Fz = 120 kN settle on a rotational cycle (psi 0.107 / 0.139 rad,
10.5 Hz) from some starts and on a lateral one (delta 0.025 rad, 17.3 Hz) from others. One
start finds one of them. :func:`run_starts` runs a set of :class:`Start` s (psi(0), delta(0))
and returns the distinct attractors they reached (:class:`PointAttractors`).

**Settled** outcomes only are attractors: class ``stable``, ``rotational-dominant``,
``lateral-dominant`` or ``diverged`` (:data:`ATTRACTOR_CLASSES`) and, for the shimmy classes,
an envelope growth rate within +-``settled_rate`` (0.003 1/s: 1.5 % over the 5 s window, a
third of the classes' growth_tol). A ``growing``, ``onset`` or ``decaying`` response, a
shimmy response still changing faster than that, or a failed run has not shown which
attractor it goes to: such starts are *unresolved* (attractor index -1). The stricter rate
matters at lightly damped points: a lateral start delta0 = 0.01 rad at a linearly stable
point can still swing at 0.009 rad after 30 s, decaying at 0.008 1/s (coulomb9, V = 63.5
m/s, Fz = 79 kN; 0.0064 rad at 90 s), which growth_tol alone would call a lateral cycle
coexisting with the equilibrium.

**Identity** (:func:`group_attractors`): two settled outcomes are the same attractor when
they have the same class (the two shimmy classes count as one here: they label a cycle by
its amplitude ratio) and, for shimmy cycles, psi_amp and delta_amp each agree within
``amplitude_rtol`` (10 %) of the outcomes' largest amplitude (so the small coordinate of a
cycle is compared on the cycle's scale) plus ``stable_amplitude`` (1e-3 rad, the metrics'
"practically zero"), and their frequencies within ``frequency_rtol`` (5 %). ``stable`` and
``diverged`` outcomes are one attractor each (the equilibrium; the run leaving the valid
range). The tolerances are far wider than the spread of one attractor reached from
different starts (< 1 % in amplitude, < 0.1 % in frequency at the point above) and far
narrower than the distance between distinct ones (a factor 10 in amplitude, 1.6 in
frequency).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .metrics import SHIMMY, MetricOptions, ResponseMetrics
from .simulate import SimulationOptions, simulate_many

#: classes of a settled outcome: the attractors a start can reach
ATTRACTOR_CLASSES = ("stable", "rotational-dominant", "lateral-dominant", "diverged")
#: outcome classes compared by class alone (an equilibrium; leaving the valid range)
CLASS_ONLY = ("stable", "diverged")
#: start coordinate -> valid open range [rad] (SimulationOptions' checks)
START_RANGES = {"psi0": (-1.0, 1.0), "delta0": (-0.5, 0.5)}
#: recommended extra starts of a multi-start map, with the paper's psi0 = 0.02: smaller and
#: larger torsion, and a lateral start (``--starts`` syntax, see :func:`parse_starts`)
RECOMMENDED_STARTS = "psi0=0.01,0.05,0.2 delta0=0.01"


class StartsError(ValueError):
    """A bad ``--starts`` text or start value."""


@dataclass(frozen=True)
class Start:
    """An initial condition: psi(0) = ``psi0`` and delta(0) + ``delta0`` [rad] on the run's
    start (``SimulationOptions.start``: the paper's or the static one)."""

    psi0: float = 0.02
    delta0: float = 0.0

    def __post_init__(self) -> None:
        for name in START_RANGES:
            lo, hi = START_RANGES[name]
            value = getattr(self, name)
            if not (lo < value < hi):
                raise StartsError(f"start {name} = {value:g} rad is outside its valid range "
                                  f"({lo:g}, {hi:g}) rad")
        if self.psi0 == 0 and self.delta0 == 0:
            raise StartsError("a start needs psi0 or delta0 not 0 (psi0 = delta0 = 0 is the undisturbed "
                              "straight run, which never leaves the equilibrium)")

    @property
    def label(self) -> str:
        """``psi0=0.02``, ``delta0=0.01`` or ``psi0=0.02 delta0=0.01``."""
        parts = [f"{n}={getattr(self, n):g}" for n in START_RANGES if getattr(self, n) != 0]
        return " ".join(parts)

    def options(self, sim: SimulationOptions) -> SimulationOptions:
        """``sim`` with this start's psi0 and delta0."""
        return replace(sim, psi0=self.psi0, delta0=self.delta0)

    @classmethod
    def of(cls, sim: SimulationOptions) -> Start:
        """The start of ``sim`` (its psi0, delta0)."""
        return cls(sim.psi0, sim.delta0)


def parse_starts(text: str | Sequence[str]) -> tuple[Start, ...]:
    """Starts from ``--starts`` text: space-separated items ``NAME=V1,V2,...`` with NAME psi0
    or delta0 [rad]; every value is one start with the other angle 0 (``psi0=0.01,0.05
    delta0=0.01``: three starts). Duplicates are dropped; order is kept. StartsError naming
    the item otherwise."""
    items = text.split() if isinstance(text, str) else [w for t in text for w in str(t).split()]
    if not items:
        raise StartsError(f"--starts: no start given (expected e.g. {RECOMMENDED_STARTS!r})")
    starts: list[Start] = []
    for item in items:
        m = re.fullmatch(r"([A-Za-z_0-9]+)=(.+)", item)
        if m is None or m.group(1) not in START_RANGES:
            raise StartsError(f"--starts item {item!r} is not NAME=V1,V2,... with NAME psi0 or delta0 [rad] "
                              f"(e.g. {RECOMMENDED_STARTS!r})")
        name = m.group(1)
        for text_value in m.group(2).split(","):
            try:
                value = float(text_value)
            except ValueError:
                raise StartsError(f"--starts item {item!r}: {text_value!r} is not a number [rad]") from None
            if not math.isfinite(value):
                raise StartsError(f"--starts item {item!r}: {name} must be finite, got {text_value!r}")
            try:
                start = Start(**{"psi0": 0.0, "delta0": 0.0, name: value})
            except StartsError as exc:
                raise StartsError(f"--starts item {item!r}: {exc}") from None
            if start not in starts:
                starts.append(start)
    return tuple(starts)


def with_primary(primary: Start, extra: Sequence[Start]) -> tuple[Start, ...]:
    """``primary`` first (the paper's single start: its class is the map's ``classification``),
    then the ``extra`` starts that differ from it."""
    return (primary, *(s for s in extra if s != primary))


@dataclass(frozen=True)
class AttractorTolerance:
    """Which outcomes are settled (a shimmy class with |growth rate| <= ``settled_rate``
    [1/s]) and when two settled outcomes of one class are one attractor: psi_amp and
    delta_amp within ``amplitude_rtol`` [-] x the larger amplitude of the two + the metrics'
    stable_amplitude [rad], and frequencies within ``frequency_rtol`` [-] x the larger (see
    the module docstring)."""

    amplitude_rtol: float = 0.1
    frequency_rtol: float = 0.05
    settled_rate: float = 0.003

    def __post_init__(self) -> None:
        for name in ("amplitude_rtol", "frequency_rtol"):
            value = getattr(self, name)
            if not (0 < value < 1):
                raise ValueError(f"attractor tolerance {name} = {value!r} is outside (0, 1)")
        if not (0 < self.settled_rate < math.inf):
            raise ValueError(f"attractor tolerance settled_rate = {self.settled_rate!r} 1/s is outside "
                             f"(0, inf)")

    def to_attrs(self) -> dict:
        return {"amplitude_rtol": self.amplitude_rtol, "frequency_rtol": self.frequency_rtol,
                "settled_rate": self.settled_rate}

    def settled(self, classification: str, growth: float) -> bool:
        """True if an outcome of this class and growth rate [1/s] (NaN: below the noise
        floor, settled) has reached its attractor."""
        if classification not in ATTRACTOR_CLASSES:
            return False
        return classification in CLASS_ONLY or not abs(growth) > self.settled_rate


@dataclass(frozen=True)
class Attractor:
    """One distinct settled response: its class, psi and delta amplitudes [rad] and frequency
    [Hz] (those of the first start that reached it) and the indices of every start reaching it."""

    classification: str
    psi_amp: float
    delta_amp: float
    frequency: float
    starts: tuple[int, ...]


def _close(a: float, b: float, rtol: float, atol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= rtol * max(abs(a), abs(b)) + atol


def same_attractor(cls_a: str, amps_a: tuple[float, float, float], cls_b: str,
                   amps_b: tuple[float, float, float], tol: AttractorTolerance,
                   stable_amplitude: float) -> bool:
    """True if two settled outcomes (class, (psi_amp, delta_amp, frequency)) are one attractor.
    The two shimmy classes compare as one (by amplitudes and frequency): they only label a
    cycle by its amplitude ratio, and a cycle near psi_amp = delta_amp can get either label."""
    if cls_a != cls_b and not (cls_a in SHIMMY and cls_b in SHIMMY):
        return False
    if cls_a in CLASS_ONLY:
        return True
    (pa, da, fa), (pb, db, fb) = amps_a, amps_b
    freq_ok = (math.isnan(fa) and math.isnan(fb)) or _close(fa, fb, tol.frequency_rtol, 0.0)
    scale = max((abs(a) for a in (pa, da, pb, db) if not math.isnan(a)), default=0.0)
    atol = tol.amplitude_rtol * scale + stable_amplitude
    return _close(pa, pb, 0.0, atol) and _close(da, db, 0.0, atol) and freq_ok


def group_attractors(classes: Sequence[str], psi_amp: Sequence[float], delta_amp: Sequence[float],
                     frequency: Sequence[float], tol: AttractorTolerance | None = None,
                     stable_amplitude: float = MetricOptions().stable_amplitude,
                     growth: Sequence[float] | None = None) -> tuple[list[int], list[Attractor]]:
    """Distinct attractors of the outcomes of a set of starts (one entry per start, in start
    order; ``growth``: their growth rates [1/s], None: all settled): (attractor index per
    start, -1 where the outcome is not settled (:meth:`AttractorTolerance.settled`); the
    attractors in order of the first start reaching each). Each settled outcome joins the
    first attractor it is the same as (:func:`same_attractor`, against that attractor's first
    outcome)."""
    tol = tol or AttractorTolerance()
    of: list[int] = []
    found: list[tuple[str, tuple[float, float, float], list[int]]] = []
    for i, cls in enumerate(classes):
        if not tol.settled(cls, math.nan if growth is None else float(growth[i])):
            of.append(-1)
            continue
        amps = (float(psi_amp[i]), float(delta_amp[i]), float(frequency[i]))
        for k, (c, a, members) in enumerate(found):
            if same_attractor(cls, amps, c, a, tol, stable_amplitude):
                members.append(i)
                of.append(k)
                break
        else:
            found.append((cls, amps, [i]))
            of.append(len(found) - 1)
    return of, [Attractor(c, *a, tuple(members)) for c, a, members in found]


@dataclass(frozen=True)
class PointAttractors:
    """The outcome of every start at one point and the distinct attractors they reached."""

    starts: tuple[Start, ...]
    metrics: tuple[ResponseMetrics, ...]  # per start
    attractors: tuple[Attractor, ...]
    attractor_of: tuple[int, ...]  # per start: index into attractors, -1 unresolved
    results: tuple | None = None  # per start SimulationResult (keep_results=True)

    @property
    def n_attractors(self) -> int:
        return len(self.attractors)

    @property
    def multistable(self) -> bool:
        """More than one distinct attractor was reached (bistable with two)."""
        return self.n_attractors > 1

    @property
    def unresolved(self) -> tuple[int, ...]:
        """Indices of the starts whose response had not settled (or whose run failed)."""
        return tuple(i for i, k in enumerate(self.attractor_of) if k < 0)

    def describe(self) -> str:
        """One line per attractor: class, amplitudes, frequency, the starts reaching it."""
        lines = []
        for a in self.attractors:
            who = ", ".join(self.starts[i].label for i in a.starts)
            amp = ("" if a.classification in CLASS_ONLY else
                   f", psi_amp {a.psi_amp:.4g} rad, delta_amp {a.delta_amp:.4g} rad, f {a.frequency:.4g} Hz")
            lines.append(f"{a.classification}{amp} <- {who}")
        for i in self.unresolved:
            lines.append(f"unresolved ({self.metrics[i].classification}) <- {self.starts[i].label}")
        return "\n".join(lines)


def run_starts(model, p, starts: Sequence[Start], sim: SimulationOptions | None = None,
               met: MetricOptions | None = None, tol: AttractorTolerance | None = None,
               keep_results: bool = False) -> PointAttractors:
    """Simulate ``model`` at parameters ``p`` [np] from every start (``sim`` with each start's
    psi0 and delta0) and group the outcomes into distinct attractors (:func:`group_attractors`).
    ``keep_results``: also keep every run's SimulationResult (e.g. to plot both responses)."""
    sim = sim or SimulationOptions()
    if not starts:
        raise StartsError("run_starts: no start given")
    runs = simulate_many(model, np.tile(np.asarray(p, dtype=float), (len(starts), 1)),
                         [s.options(sim) for s in starts])  # the starts in SIMD lanes
    return group_runs(starts, runs, met, tol, keep_results)


def group_runs(starts: Sequence[Start], runs: Sequence, met: MetricOptions | None = None,
               tol: AttractorTolerance | None = None, keep_results: bool = False) -> PointAttractors:
    """The runs of ``starts`` at one point (SimulationResults, in the starts' order) measured
    and grouped into distinct attractors (:func:`group_attractors`); ``keep_results``: the
    runs kept too."""
    met = met or MetricOptions()
    metrics = [r.metrics(met) for r in runs]
    of, attractors = group_attractors([m.classification for m in metrics], [m.psi_amp for m in metrics],
                                      [m.delta_amp for m in metrics], [m.frequency for m in metrics], tol,
                                      met.stable_amplitude, [m.growth_rate for m in metrics])
    return PointAttractors(tuple(starts), tuple(metrics), tuple(attractors), tuple(of),
                           tuple(runs) if keep_results else None)


def attractor_arrays(classes: np.ndarray, psi_amp: np.ndarray, delta_amp: np.ndarray,
                     frequency: np.ndarray, growth: np.ndarray, tol: AttractorTolerance | None = None,
                     stable_amplitude: float = MetricOptions().stable_amplitude):
    """:func:`group_attractors` over points: inputs [n, S] (class labels, amplitudes [rad],
    frequency [Hz], growth rate [1/s]); returns (attractor index per start [n, S] int, list
    per point of its attractors)."""
    n, n_starts = classes.shape
    of = np.full((n, n_starts), -1, dtype=np.int8)
    per_point = []
    for i in range(n):
        idx, att = group_attractors(list(classes[i]), psi_amp[i], delta_amp[i], frequency[i], tol,
                                    stable_amplitude, growth[i])
        of[i] = idx
        per_point.append(att)
    return of, per_point
