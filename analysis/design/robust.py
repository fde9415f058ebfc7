"""Robustness of a design to uncertain parameters: worst case, Sobol indices, robust design.

An :class:`Uncertain` parameter has an interval [lo, hi] (``dist="uniform"``) or a normal
distribution (``dist="normal"``, ``lo`` = mean, ``hi`` = standard deviation; its interval for
the worst case is mean +- 3 sd, clipped to the parameter's valid range).

* :func:`worst_case`: max over the uncertainty box and the envelope of the margin q. The
  envelope search at nominal values gives the worst points W; the box is searched from its
  centre and (for up to 6 parameters) all its vertices, the best start is refined by L-BFGS-B
  on max_{w in W} q with the exact gradient d q/d theta (:mod:`.margin`), then the envelope
  search runs again at the worst theta and W grows until nothing new is found. A local
  method: a worse interior maximum away from every start can be missed.
* :func:`sobol_indices`: first-order and total Sobol indices (SALib, Saltelli/Sobol'
  sampling) of any batched function; :func:`design_sobol` applies it to the worst margin q at
  one operating point (default: the design's worst point), evaluated on stacked eigenvalues.
* :func:`robust_search`: the search for :func:`.solve.solve_design` that returns the worst
  (V, Fz, theta) points, so the design meets the margin for the worst case.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from ...model.parameters import ParameterError, specs_of
from .margin import Counter, margin_stack, point_margins
from .search import EnvelopeSearch

DISTS = ("uniform", "normal")


@dataclass(frozen=True)
class Uncertain:
    """An uncertain parameter: uniform on [lo, hi], or normal (lo = mean, hi = sd) [SI]."""

    name: str
    lo: float
    hi: float
    dist: str = "uniform"

    def __post_init__(self) -> None:
        if self.dist not in DISTS:
            raise ParameterError(f"uncertain {self.name!r}: distribution {self.dist!r} is not one of {DISTS}")
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
            raise ParameterError(f"uncertain {self.name!r}: values must be finite")
        if self.dist == "uniform" and not self.lo < self.hi:
            raise ParameterError(f"uncertain {self.name!r}: empty interval [{self.lo:g}, {self.hi:g}]")
        if self.dist == "normal" and not self.hi > 0:
            raise ParameterError(f"uncertain {self.name!r}: standard deviation {self.hi:g} must be > 0")

    def interval(self, family: str | None = None) -> tuple[float, float]:
        lo, hi = (self.lo, self.hi) if self.dist == "uniform" else (self.lo - 3 * self.hi,
                                                                    self.lo + 3 * self.hi)
        if family is not None:
            spec = specs_of(family)[self.name]
            eps = 1e-12 * max(abs(lo), abs(hi), 1.0)
            lo = max(lo, spec.lo + (eps if spec.lo_open else 0.0))
            hi = min(hi, spec.hi - (eps if spec.hi_open else 0.0))
        return lo, hi

    def salib(self) -> tuple[list[float], str]:
        return ([self.lo, self.hi], "unif") if self.dist == "uniform" else ([self.lo, self.hi], "norm")


def check_uncertain(problem, uncertain: Sequence[Uncertain]) -> None:
    specs = specs_of(problem.model.family)
    for u in uncertain:
        if u.name not in problem.model.param_names:
            raise ParameterError(f"uncertain parameter {u.name!r} is not a parameter of "
                                 f"{problem.model.name}; its parameters are {problem.model.param_names}")
        if u.name in problem.names or u.name in ("V", "Fz"):
            raise ParameterError(f"{u.name!r} cannot be uncertain: it is a design variable or an "
                                 f"operating condition")
        lo, hi = u.interval()
        for v in (lo, hi) if u.dist == "uniform" else (u.lo,):
            specs[u.name].check(v)


@dataclass
class WorstCase:
    """Worst margin over the uncertainty box and the envelope."""

    q: float
    V: float
    Fz: float
    theta: dict[str, float]
    nominal_q: float
    rounds: int
    nominal_points: list = field(default_factory=list, repr=False)  # the nominal worst points

    def as_dict(self) -> dict:
        return {"q": self.q, "V": self.V, "Fz": self.Fz, "theta": dict(self.theta),
                "nominal_q": self.nominal_q, "rounds": self.rounds}


def worst_case(problem, d: np.ndarray, uncertain: Sequence[Uncertain], n_v: int = 24, n_fz: int = 41,
               max_rounds: int = 5, counter: Counter | None = None) -> WorstCase:
    """Worst margin over box x envelope at design d (see module doc)."""
    check_uncertain(problem, uncertain)
    counter = counter or Counter()
    names = [u.name for u in uncertain]
    lo, hi = (np.array(v) for v in zip(*(u.interval(problem.model.family) for u in uncertain),
                                       strict=True))
    es = EnvelopeSearch(problem, n_v, n_fz, counter=counter)

    def theta(z):
        return dict(zip(names, (lo + (hi - lo) * np.asarray(z)).tolist(), strict=True))

    nominal = es.run(problem.params(d))
    W = [(w.V, w.Fz) for w in nominal.points]

    def value(z, grad=False):
        best, g = -np.inf, np.zeros(len(names))
        for V, Fz in W:
            pm = point_margins(problem.model, problem.margin,
                               problem.params(d, {"V": V, "Fz": Fz, **theta(z)}),
                               names if grad else None, problem.exclude_modes, counter)
            if pm.q[0] > best:
                best = float(pm.q[0])
                g = pm.dq[0] * (hi - lo) if grad else g
        return (best, g) if grad else best

    starts = [np.full(len(names), 0.5)]
    if len(names) <= 6:
        starts += [np.array(c, float) for c in itertools.product((0.0, 1.0), repeat=len(names))]
    z = max(starts, key=value)
    rounds = 0
    while rounds < max_rounds:
        rounds += 1
        r = minimize(lambda z: tuple(-v for v in value(z, True)), z, jac=True, method="L-BFGS-B",
                     bounds=[(0.0, 1.0)] * len(names))
        z = r.x if -r.fun >= value(z) else z
        found = es.run(problem.params(d, theta(z)))
        new = [(w.V, w.Fz) for w in found.points if all(abs(w.V - V) > 1e-9 * V or abs(w.Fz - F) > 1e-6
                                                         for V, F in W)]
        if found.worst.q <= value(z) + 1e-12 or not new:
            break
        W += new
    final = found if rounds else es.run(problem.params(d, theta(z)))  # z is unchanged since found
    return WorstCase(final.worst.q, final.worst.V, final.worst.Fz, theta(z), nominal.worst.q, rounds,
                     nominal.points)


def robust_search(problem, uncertain: Sequence[Uncertain], opts, counter: Counter) -> Callable:
    """``search(d)`` for :func:`.solve.solve_design`: worst (V, Fz, theta) points first."""
    def search(d):
        wc = worst_case(problem, d, uncertain, opts.n_v, opts.n_fz, counter=counter)
        pts = [({"V": wc.V, "Fz": wc.Fz, **wc.theta}, wc.q)]
        pts += [({"V": w.V, "Fz": w.Fz}, w.q) for w in wc.nominal_points]
        return sorted(pts, key=lambda t: -t[1])

    return search


def sobol_indices(fun: Callable[[np.ndarray], np.ndarray], uncertain: Sequence[Uncertain], n: int = 1024,
                  seed: int = 1) -> dict[str, dict[str, float]]:
    """First-order S1 and total ST Sobol indices (with 95 % confidence) of ``fun``.

    ``fun(X)`` maps samples X [m, k] (columns in the order of ``uncertain``) to outputs [m].
    Saltelli/Sobol' sampling with ``n`` base samples (a power of 2): n (k + 2) evaluations.
    """
    from SALib.analyze import sobol as sobol_analyze
    from SALib.sample import sobol as sobol_sample

    if n < 2 or n & (n - 1):
        raise ParameterError(f"Sobol base sample count n = {n} must be a power of 2 (>= 2)")
    bounds, dists = zip(*(u.salib() for u in uncertain), strict=True)
    spec = {"num_vars": len(uncertain), "names": [u.name for u in uncertain], "bounds": list(bounds),
            "dists": list(dists)}
    X = sobol_sample.sample(spec, n, calc_second_order=False, seed=seed)
    Y = np.asarray(fun(X), dtype=float)
    if not np.all(np.isfinite(Y)):
        raise ParameterError(f"Sobol indices: the function is not finite at {int((~np.isfinite(Y)).sum())} "
                             f"of {Y.size} samples (no equilibrium there?); narrow the distributions")
    S = sobol_analyze.analyze(spec, Y, calc_second_order=False, seed=seed)
    return {u.name: {"S1": float(S["S1"][i]), "S1_conf": float(S["S1_conf"][i]),
                     "ST": float(S["ST"][i]), "ST_conf": float(S["ST_conf"][i])}
            for i, u in enumerate(uncertain)}


def design_sobol(problem, d: np.ndarray, uncertain: Sequence[Uncertain], V: float, Fz: float,
                 n: int = 1024, seed: int = 1) -> dict[str, dict[str, float]]:
    """Sobol indices of the worst margin q at (V, Fz) for design d (batched eigenvalues)."""
    check_uncertain(problem, uncertain)
    cols = [problem.index(u.name) for u in uncertain]
    base = problem.params(d, {"V": V, "Fz": Fz})

    def fun(X):
        P = np.tile(base, (len(X), 1))
        P[:, cols] = X
        return margin_stack(problem.model, problem.margin, P, problem.exclude_modes)

    return sobol_indices(fun, uncertain, n, seed)
