"""The worst points of the operating envelope for one design: the inner max of the design problem.

m(V) = max over Fz in [Fz_lo, Fz_max(V)] of the worst margin q(V, Fz) (:func:`.margin.margin_stack`).

1. Along Fz at each V (a "line"): the margins on the boundary machinery's bracket grid of
   Fz (``n_fz`` points over the envelope's load interval at that V, the same stacked
   equilibria + Jacobians + eigenvalues that :func:`..linear.boundary.stability_boundary`
   brackets with), then a bounded Brent maximization in the two grid intervals around the
   best interior grid point (an edge maximum is taken as it is: it is the envelope's edge).
2. Along V: m(V) on ``n_v`` speeds over the envelope (geometric spacing when V spans more
   than a factor 4: the tread damping c_lambda/V changes fastest at low speed), then every
   local maximum of m within ``keep`` (default 0.05, in q's unit) of the largest (rising by
   more than ``PLATEAU`` above a neighbour) is refined by a bounded Brent
   maximization of m(V) over its two neighbouring intervals.

The refined local maxima are the worst points: at an optimum they are where the margin is
active (q = 0), i.e. where the sigma-shifted boundary Fz_sigma(V) (``stability_boundary`` with
``neutral_tol = -sigma``) touches the envelope. A maximum of q narrower than the grid spacing
in both V and Fz can be missed (as two cancelling crossings in one bracket are in the
boundary search): raise ``n_v`` / ``n_fz``; the final check on a dense grid
(:func:`dense_check`) reports the largest q seen there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from .margin import Counter, margin_stack

DEFAULT_NV = 24
DEFAULT_NFZ = 41
#: a local maximum must rise this much above a neighbour (else a flat plateau, e.g. a mode whose
#: margin does not depend on V, would give one "maximum" per grid speed) [1/s or -]
PLATEAU = 1e-9


@dataclass(frozen=True)
class WorstPoint:
    """A local maximum of the margin q over the envelope [V m/s, Fz N, q 1/s or -]."""

    V: float
    Fz: float
    q: float


@dataclass
class SearchResult:
    points: list[WorstPoint]  # local maxima, worst first

    @property
    def worst(self) -> WorstPoint:
        return self.points[0]


def speeds(v_lo: float, v_hi: float, n: int) -> np.ndarray:
    if v_hi == v_lo or n < 2:
        return np.array([v_lo])
    return np.geomspace(v_lo, v_hi, n) if v_hi > 4 * v_lo else np.linspace(v_lo, v_hi, n)


class EnvelopeSearch:
    """Worst points of problem's envelope at a given full parameter vector (see module doc)."""

    def __init__(self, problem, n_v: int = DEFAULT_NV, n_fz: int = DEFAULT_NFZ, keep: float = 0.05,
                 xtol: float = 1e-7, counter: Counter | None = None):
        if n_v < 1 or n_fz < 2:
            raise ValueError(f"envelope search needs n_v >= 1 and n_fz >= 2, got {n_v}, {n_fz}")
        self.problem, self.n_v, self.n_fz, self.keep, self.xtol = problem, n_v, n_fz, keep, xtol
        self.counter = counter or Counter()

    def _q(self, p: np.ndarray, V: np.ndarray, Fz: np.ndarray) -> np.ndarray:
        pr = self.problem
        P = np.tile(p, (len(V), 1))
        P[:, pr.index("V")], P[:, pr.index("Fz")] = V, Fz
        q = margin_stack(pr.model, pr.margin, P, pr.exclude_modes, self.counter)
        return np.where(np.isfinite(q), q, -np.inf)

    def line(self, p: np.ndarray, V: float) -> tuple[float, float]:
        """(Fz*, q*) maximizing q along Fz at speed V."""
        env = self.problem.envelope
        self.counter.lines += 1
        lo, hi = env.fz_lo, float(env.fz_max(V))
        if hi <= lo:
            return lo, float(self._q(p, np.array([V]), np.array([lo]))[0])
        F = np.linspace(lo, hi, self.n_fz)
        q = self._q(p, np.full(F.size, V), F)
        j = int(np.argmax(q))
        if 0 < j < F.size - 1 and np.isfinite(q[j]):
            r = minimize_scalar(lambda f: -self._q(p, np.array([V]), np.array([f]))[0],
                                bounds=(F[j - 1], F[j + 1]), method="bounded",
                                options={"xatol": self.xtol * max(hi, 1.0)})
            if -r.fun > q[j]:
                return float(r.x), float(-r.fun)
        return float(F[j]), float(q[j])

    def run(self, p: np.ndarray) -> SearchResult:
        env = self.problem.envelope
        Vs = speeds(env.v_lo, env.v_hi, self.n_v)
        lines = [self.line(p, v) for v in Vs]
        m = np.array([q for _, q in lines])
        top = float(np.max(m))
        nb = [[m[j] for j in (i - 1, i + 1) if 0 <= j < len(Vs)] for i in range(len(Vs))]
        cand = [i for i in range(len(Vs)) if all(m[i] >= v for v in nb[i]) and m[i] >= top - self.keep
                and (i == int(np.argmax(m)) or any(m[i] > v + PLATEAU for v in nb[i]))]
        points = []
        for i in cand:
            best = WorstPoint(float(Vs[i]), lines[i][0], float(m[i]))
            if 0 < i < len(Vs) - 1:
                cache: dict[float, tuple[float, float]] = {}

                def neg(v, cache=cache):
                    cache[v] = self.line(p, v)
                    return -cache[v][1]

                r = minimize_scalar(neg, bounds=(Vs[i - 1], Vs[i + 1]), method="bounded",
                                    options={"xatol": self.xtol * env.v_hi})
                fz, q = cache[r.x] if r.x in cache else self.line(p, r.x)
                if q > best.q:
                    best = WorstPoint(float(r.x), fz, q)
            points.append(best)
        points.sort(key=lambda w: -w.q)
        return SearchResult(points)


def dense_check(problem, p: np.ndarray, n_v: int = 200, n_fz: int = 200,
                counter: Counter | None = None) -> tuple[float, WorstPoint]:
    """Largest q on a dense n_v x n_fz grid over the envelope (an independent check)."""
    env = problem.envelope
    Vs = np.linspace(env.v_lo, env.v_hi, n_v) if env.v_hi > env.v_lo else np.array([env.v_lo])
    t = np.linspace(0.0, 1.0, n_fz)
    V = np.repeat(Vs, t.size)
    F = env.fz_lo + np.tile(t, Vs.size) * (np.repeat(np.asarray(env.fz_max(Vs), float), t.size)
                                          - env.fz_lo)
    P = np.tile(p, (V.size, 1))
    P[:, problem.index("V")], P[:, problem.index("Fz")] = V, F
    q = margin_stack(problem.model, problem.margin, P, problem.exclude_modes, counter)
    k = int(np.nanargmax(q))
    return float(q[k]), WorstPoint(float(V[k]), float(F[k]), float(q[k]))
