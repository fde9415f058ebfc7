"""Where time integrations settle: multi-start runs at one point, and the atlas's check.

:func:`attractors` runs :data:`STARTS` (small and large psi0 and delta0 on the static
equilibrium) at one point (:func:`attractors_at`: at several, all runs in SIMD lanes) and
groups them as :func:`..nonlinear.attractors.run_starts` does; it says for
each start where it settled (:class:`Outcome`): on the ``equilibrium``, on a periodic
``cycle`` (a settled shimmy class whose peaks over the last window vary by less than
``MODULATION_TOL``: a torus' modulated motion is not a cycle), ``unsettled`` (still growing
or decaying at t_end, or quasi-periodic), or ``diverged``. :func:`verify_atlas` samples grid
points of every region of a :class:`~.atlas.StabilityAtlas`, labels each from its runs
with the atlas's own rules (:func:`observed_label`) and lists the points where the two
labels differ.

Large torsional cycles of ``nonlinear5`` reach |psi| ~ 1.5 rad, beyond the map's default
limit of 1 rad, so these runs use :data:`LIMITS` (|psi| <= pi: the wheel turned sideways
ends the run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..nonlinear.attractors import PointAttractors, Start, group_runs
from ..nonlinear.simulate import SimulationOptions, StateLimits, simulate_many

#: small and large disturbances (psi0, delta0 [rad] on the static equilibrium); 0.95 rad is
#: inside the large torsional cycles' basin (they reach 1.08-1.47 rad on seed-table1-klambda3)
STARTS = (Start(0.02), Start(0.0, 0.02), Start(0.95), Start(0.0, 0.2))
#: the large ones only: settled-run probes for cycle families that no Hopf point reaches
LARGE_STARTS = STARTS[2:]
#: relative spread (max - min) / max of the window's peaks below this is a periodic cycle
MODULATION_TOL = 0.02
#: limits of these runs: large cycles exceed the map's |psi| <= 1 rad
LIMITS = StateLimits(state_abs_max={"psi": math.pi, "delta": 1.0, "beta": 1.0, "lambda": 2.0})
#: the runs: 60 s from the static equilibrium, metrics over the last 4 s
SIM = SimulationOptions(t_end=60.0, window=4.0, start="static", limits=LIMITS, reltol=1e-8,
                        abstol=1e-10)
#: the probes' runs (:func:`.atlas._slice`): as SIM at the maps' tolerances, and by
#: :func:`attractors`' ``first = PROBE_FIRST`` only the unsettled ones run the whole 60 s.
#: Measured on the 116 probe points of the nonlinear5 window atlas: every run ends the same
#: kind (equilibrium, cycle, unsettled) as with SIM, at 0.45x its cost; 115 of 232 runs
#: have settled after 20 s. A cycle found is corrected on the collocation mesh anyway.
PROBE_SIM = replace(SIM, reltol=1e-6, abstol=1e-8)
PROBE_FIRST = 20.0
#: outcome kinds
EQUILIBRIUM, CYCLE, UNSETTLED, DIVERGED = "equilibrium", "cycle", "unsettled", "diverged"


@dataclass(frozen=True)
class Outcome:
    """Where one run settled: kind, amplitudes [rad] and frequency [Hz] over the last window."""

    kind: str
    psi_amp: float
    delta_amp: float
    frequency: float
    growth: float  # 1/s, envelope of the larger of psi and delta
    start: tuple[float, float]  # (psi0, delta0) [rad]
    modulation: float = math.nan  # (max - min) / max of the window's peaks
    x_end: np.ndarray = field(repr=False, default=None)  # the final state
    message: str = ""

    def text(self) -> str:
        where = f"from psi0 = {self.start[0]:g}, delta0 = {self.start[1]:g} rad"
        if self.kind == EQUILIBRIUM:
            return f"{where}: equilibrium"
        if self.kind == DIVERGED:
            return f"{where}: diverged ({self.message})"
        return (f"{where}: {self.kind} psi {self.psi_amp:.3g} rad, delta {self.delta_amp:.3g} rad, "
                f"{self.frequency:.3g} Hz (growth {self.growth:.2g} 1/s, peaks vary "
                f"{100 * self.modulation:.2g} %)")


def _modulation(t: np.ndarray, x: np.ndarray) -> float:
    """(max - min) / max of the swings' peaks |x - mean| of one signal (inf if < 4 peaks)."""
    d = np.abs(x - np.mean(x))
    i = np.flatnonzero((d[1:-1] > d[:-2]) & (d[1:-1] >= d[2:])) + 1
    return float(np.ptp(d[i]) / np.max(d[i])) if len(i) >= 4 else math.inf


def attractors(model, p: np.ndarray, starts=STARTS, sim: SimulationOptions = SIM,
               first: float | None = None) -> list[Outcome]:
    """Where each start settles at parameters ``p`` (module docstring).

    ``first`` [s]: run every start this long first and go on to ``sim.t_end`` (from where
    it stopped, the same window at the end) only with the runs that have not settled by
    then: a run already on the equilibrium or on a periodic cycle stays there.
    """
    return attractors_at(model, [p], starts, sim, first)[0]


def attractors_at(model, points, starts=STARTS, sim: SimulationOptions = SIM,
                  first: float | None = None) -> list[list[Outcome]]:
    """:func:`attractors` at every parameter row of ``points`` [k, np]: the (first) runs of
    all points and starts advance together in SIMD lanes (one ``simulate_many`` call, each
    run bit for bit the one :func:`simulate` gives)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    short = first is not None and first < sim.t_end
    opts = [s.options(replace(sim, t_end=first) if short else sim) for s in starts]
    runs = simulate_many(model, np.repeat(points, len(starts), axis=0), opts * len(points))
    n = len(starts)
    out = [_outcomes(model, group_runs(starts, runs[k * n:(k + 1) * n], keep_results=True))
           for k in range(len(points))]
    if not short:
        return out
    rest = replace(sim, t_end=sim.t_end - first)
    todo = [(i, k) for i, outs in enumerate(out) for k, o in enumerate(outs) if o.kind == UNSETTLED]
    if todo:  # the rest of these runs, from their end states, together in lanes
        runs = simulate_many(model, points[[i for i, _ in todo]], rest,
                             x0=[out[i][k].x_end for i, k in todo])
        for (i, k), r in zip(todo, runs, strict=True):
            start = Start(*out[i][k].start)
            out[i][k] = _outcomes(model, group_runs((start,), [r], keep_results=True))[0]
    return out


def _outcomes(model, pa: PointAttractors) -> list[Outcome]:
    """The :class:`Outcome` of every run of a ``group_runs`` result (kept results)."""
    outs = []
    for s, m, r, k in zip(pa.starts, pa.metrics, pa.results, pa.attractor_of, strict=True):
        start = (s.psi0, s.delta0)
        if m.status != "ok" or m.classification in ("diverged", "failed"):
            outs.append(Outcome(DIVERGED, math.nan, math.nan, math.nan, math.nan, start,
                                message=f"{r.status}: {r.message}"))
            continue
        x_end = r.x[:, -1].copy()
        # the equilibrium only if the small response is not growing (a soft onset's cycle or
        # a slowly growing mode stay below the metrics' 1e-3 rad for a long time)
        if k >= 0 and pa.attractors[k].classification == "stable" and not m.growth_rate > 0:
            outs.append(Outcome(EQUILIBRIUM, m.psi_amp, m.delta_amp, math.nan, m.growth_rate,
                                start, 0.0, x_end))
            continue
        w = r.window_mask()
        lead = "psi" if not m.delta_amp > m.psi_amp else "delta"
        mod = _modulation(r.t[w], r.x[model.state_index(lead)][w])
        kind = CYCLE if k >= 0 and mod <= MODULATION_TOL else UNSETTLED
        outs.append(Outcome(kind, m.psi_amp, m.delta_amp, m.frequency, m.growth_rate, start, mod,
                            x_end))
    return outs


def observed_label(outcomes: list[Outcome], modes: list[str]) -> str:
    """The atlas region (``atlas.REGIONS``) that runs ``outcomes`` show; ``modes[k]`` is the
    mode of outcome k if it is a cycle ("torsional" or "lateral"). Unsettled and diverged
    runs show neither the equilibrium nor a cycle."""
    eq = any(o.kind == EQUILIBRIUM for o in outcomes)
    cyc = {m for o, m in zip(outcomes, modes, strict=True) if o.kind == CYCLE}
    if eq:
        return "bistable" if cyc else "stable"
    if len(cyc) >= 2:
        return "two stable cycles"
    if cyc:
        return f"{cyc.pop()} shimmy"
    return "no stable state found"


def _sample(flat: np.ndarray, n: int) -> np.ndarray:
    """n entries of ``flat`` spread evenly over it (all if it has at most n)."""
    if flat.size <= n:
        return flat
    return flat[np.round(np.linspace(0, flat.size - 1, n)).astype(int)]


def check_point(model, atlas, i: int, j: int, starts=STARTS) -> tuple[str, list[Outcome]]:
    """The region that :func:`attractors` runs show at grid point (V[i], Fz[j]) of ``atlas``
    (each settled cycle named by its own amplitudes, :func:`.atlas.cycle_mode`), and the runs."""
    from .atlas import cycle_mode

    v, fz = float(atlas.v[i]), float(atlas.fz[j])
    q = np.array([atlas.params[k] for k in model.param_names])
    q[model.param_names.index("V")], q[model.param_names.index("Fz")] = v, fz
    outs = attractors(model, q, starts)
    return observed_label(outs, [cycle_mode(o.psi_amp, o.delta_amp) for o in outs]), outs


def verify_atlas(model, atlas, n: int, starts=STARTS) -> dict:
    """Check ``n`` grid points of every region of ``atlas`` by :func:`attractors` runs.

    A settled cycle's mode is its own (:func:`.atlas.cycle_mode`, the rule that names the
    atlas's cycles). Returns a
    JSON-able record: points checked and agreeing per region, and every other point with
    its runs: ``disagree`` (settled runs show another region) or ``inconclusive`` (they
    differ, and some run had not settled: e.g. next to a soft onset, where the cycle grows
    slowly and stays small); ``points``: [V, Fz, 1 agrees / 0 disagrees / 0.5 inconclusive].
    """
    labels = atlas.labels()
    by_region, disagree, inconclusive, points = {}, [], [], []
    for region in atlas.region_names:
        if region == "not computed":
            continue
        flat = np.flatnonzero(labels.ravel() == region)
        if not flat.size:
            continue
        done = 0
        for k in _sample(flat, n):
            i, j = np.unravel_index(k, labels.shape)
            seen, outs = check_point(model, atlas, int(i), int(j), starts)
            # code 1: agrees, 0: disagrees, 0.5: inconclusive
            point = [float(atlas.v[i]), float(atlas.fz[j]), 1.0]
            points.append(point)
            if seen == region:
                done += 1
                continue
            entry = {"V": float(atlas.v[i]), "Fz": float(atlas.fz[j]), "label": region,
                     "observed": seen, "runs": [o.text() for o in outs]}
            # runs that have not settled can neither confirm nor refute the label
            unsettled = any(o.kind == UNSETTLED for o in outs)
            point[2] = 0.5 if unsettled else 0.0
            (inconclusive if unsettled else disagree).append(entry)
        by_region[region] = [int(min(flat.size, n)), done]
    checked = sum(c for c, _ in by_region.values())
    return {"per_region": n, "checked": checked, "agree": sum(a for _, a in by_region.values()),
            "by_region": by_region, "disagree": disagree, "inconclusive": inconclusive,
            "points": points,
            "starts": [[s.psi0, s.delta0] for s in starts]}


def verification_lines(rec: dict) -> list[str]:
    """Summary lines of a :func:`verify_atlas` record."""
    inc = rec.get("inconclusive", [])
    lines = [f"  verification by time integration ({len(rec['starts'])} starts per point, "
             f"psi0/delta0 = {', '.join(f'{a:g}/{b:g}' for a, b in rec['starts'])} rad): "
             f"{rec['agree']} of {rec['checked']} points agree with their region, "
             f"{len(rec['disagree'])} disagree, {len(inc)} inconclusive (runs not settled)"]
    lines += [f"    {r}: {a} of {c}" for r, (c, a) in rec["by_region"].items()]
    for word, items in (("DISAGREES", rec["disagree"]), ("inconclusive", inc)):
        for d in items:
            lines.append(f"    {word} at V = {d['V']:.4g} m/s, Fz = {d['Fz'] / 1e3:.4g} kN: atlas "
                         f"'{d['label']}', runs show '{d['observed']}'")
            lines += [f"      {t}" for t in d["runs"]]
    return lines
