"""The stability atlas of a (V, Fz) window: exact curves and the regions they bound.

Contents, all computed on the compiled model (SI units):

* **Hopf curves** of every mode crossing the window (:func:`.hopf_result.hopf_analysis`,
  seeded from the crossings of a boundary scan at ``hopf_scan`` velocities and along both
  Fz edges, so every piece of a curve that enters the window is found, also a piece that
  leaves and comes back), with l1 (soft / hard onset), the critical mode, the pieces of
  each curve, and the generalized-Hopf, double-Hopf and zero-Hopf points;
* **cycle slices**: on ``n_slices`` values of Fz, a cycle branch in V from every Hopf
  point of the slice (until it reaches another Hopf point or the window's edge), and from
  every settled run of ``probes`` large-disturbance starts that lands on a cycle no branch
  holds (cycle families that never meet a Hopf point), with Floquet stability, folds of
  cycles (LPC), period doubling (PD) and torus (NS) points;
* **fold-of-cycles curves** continued in (V, Fz) from every LPC found on a slice
  (:mod:`.cycle_folds`): the edges of the bistable regions;
* **regions** on a grid of ``n_v`` velocities x the slices: the equilibrium's linear
  stability and the stable cycles present give ``REGIONS`` (``bistable``: a stable cycle
  coexists with the stable straight rolling);
* optionally a check of the regions against multi-start time integration
  (:func:`.settled_runs.verify_atlas`), the time-integration :class:`ShimmyMap` of the same
  window drawn beneath, and reference boundary curves (e.g. linear5).

The slices run through :mod:`..nonlinear.sweep_backends` (serial, or local processes).
Torus (NS) points are located on each slice and joined across slices, not continued in
two parameters.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .cycle_result import CycleBranch

if TYPE_CHECKING:
    from .cycles import CycleSettings

#: m/s: slices look for Hopf points down to this velocity, below the window
V_SEARCH_MIN = 0.5
#: region labels of the atlas grid (index = stored code)
REGIONS = ("stable", "bistable", "torsional shimmy", "lateral shimmy", "two stable cycles",
           "no stable state found", "not computed")
#: default number of velocities of the Hopf boundary scan (besides the two Fz edges)
HOPF_SCAN = 4
#: default number of velocities per slice with settled-run probes (large disturbances)
PROBES = 6
#: probes also run in the middle of the widest (at most this many) V intervals of a slice
#: where the equilibrium is unstable and no stable cycle is known, on a grid of
#: UNEXPLAINED_GRID velocities: the gear goes to some attractor there
UNEXPLAINED_PROBES = 3
UNEXPLAINED_GRID = 60
#: a settled cycle is one of a branch's if its psi and delta amplitudes agree to this
#: fraction of the larger one
SAME_CYCLE_RTOL = 0.02
#: probes also run this fraction of V below and above every Hopf point of a slice that is
#: not supercritical (hard onsets: a large cycle coexists with the stable equilibrium next
#: to the point)
HOPF_PROBE_OFFSET = 0.03
#: a run that has not settled but whose peaks vary by less than this still starts a branch
#: (a small torus around a cycle: Newton finds the cycle, stable or not)
PROBE_MODULATION = 0.2
#: an LPC within this distance of a computed fold curve (V and Fz each in units of the
#: window's width: 1 % of it), with its period within FOLD_PERIOD_RTOL of the curve's there,
#: is that curve's fold and is not continued again; curves whose points all lie so on a
#: longer one are dropped as duplicates
FOLD_SAME_TOL = 0.01
FOLD_PERIOD_RTOL = 0.02
#: a branch point covers the velocities within this relative distance of it (rounding of
#: the point a branch places on the window's edge)
COVER_RTOL = 1e-9
#: a Hopf branch whose start cycle lies more than this fraction of V from its Hopf point
#: (or that holds one cycle without leaving the window) is started again with a 10x
#: smaller hopf_amplitude, up to HOPF_RETRIES times: the start amplitude was beyond the
#: normal form's reach (coulomb9: small cycles stay in the friction layer below ~1e-3 rad)
HOPF_START_SHIFT = 0.1
HOPF_RETRIES = 2
#: corrector tolerance (max|r|) of the fold curves: the fold system's Jacobian holds a
#: difference quotient, so Newton converges only linearly near 1e-9 (the cycles' own
#: tolerance); at 1e-9 coulomb9's lateral fold curve stalls at (6.25 m/s, 124.1 kN) with
#: max|r| = 1.24e-9, at 1e-8 it runs on to the V = 5 m/s edge
FOLD_TOL = 1e-8
#: continuation steps of a fold-of-cycles curve per direction
FOLD_MAX_STEPS = 250
#: a fold curve whose mesh error estimate exceeds this times the cycles' mesh_tol (the
#: adaptive curve's points stay within ~1.1 mesh_tol, unless ntst_max is reached) gets a note
FOLD_MESH_SLACK = 1.5


def _slice_task(manifest: str, chunk_id: int, p: np.ndarray, fz: float,
                v_range: tuple[float, float], settings: CycleSettings,
                probes: int) -> tuple[float, list[CycleBranch], list[str]]:
    """All cycle branches of one Fz slice (a sweep-backend task: the model loads by path)."""
    from ..nonlinear.sweep_backends import worker_model

    return _slice(worker_model(manifest), p, fz, v_range, settings, probes)


def _slice(model, p: np.ndarray, fz: float, v_range: tuple[float, float],
           settings: CycleSettings, probes: int = 0) -> tuple[float, list[CycleBranch], list[str]]:
    from ..linear.boundary import stability_boundary
    from .cycles import CycleError

    q = p.copy()
    q[model.param_names.index("Fz")] = fz
    # Hopf points below the window start branches that enter it (a mode unstable at V_min)
    lo = min(V_SEARCH_MIN, v_range[0])
    res = stability_boundary(model, [fz], along="Fz", locate="V", p=q, locate_range=(lo, v_range[1]))
    hopfs = sorted((c for c in res.crossings if c.frequency_hz > 0), key=lambda c: c.value)
    branches, notes, done = [], [], []
    for c in hopfs:
        if any(abs(c.value - v) <= 1e-3 * max(abs(v), 1.0) for v in done):
            continue  # the end of a branch already computed
        q[model.param_names.index("V")] = c.value
        try:
            br = _hopf_branch(model, q, c, (lo, v_range[1]), settings, notes)
        except CycleError as exc:
            notes.append(f"Fz = {fz:g}: no branch from the Hopf point at V = {c.value:g}: {exc}")
            continue
        branches.append(br)
        done += [s.parameter for s in br.special if s.kind == "hopf"]
        if br.failed:
            notes.append(f"Fz = {fz:g}: branch from V = {c.value:g} ended '{br.status}' at "
                         f"V = {br.parameter[-1]:g} ({br.message})")
    if probes:
        lo_p, hi_p = v_range[0], v_range[1]
        vs = list(lo_p + (hi_p - lo_p) * (np.arange(probes) + 0.5) / probes)
        vs += [c.value * (1 + s * HOPF_PROBE_OFFSET) for c in hopfs
               if not _soft_onset(model, q, c) for s in (-1, 1)]
        # stable cycles of both modes known: whatever a probe finds, the region here is
        # `two stable cycles` or `bistable` already (asked again before each probe: an
        # earlier probe's branches may have made it so)
        vs = [float(x) for x in sorted(vs) if lo_p <= x <= hi_p and not _both_known(branches, x)]
        for v, outs in zip(vs, _probe_runs(model, q, vs), strict=True):
            if not _both_known(branches, v):
                _probe(model, q, v, v_range, settings, branches, notes, outs)
        # where straight rolling is unstable and no stable cycle is known the gear must go
        # somewhere: probe there too (a family the regular probes passed by)
        vs = _unexplained(model, q, (lo_p, hi_p), branches)
        for v, outs in zip(vs, _probe_runs(model, q, vs), strict=True):
            _probe(model, q, v, v_range, settings, branches, notes, outs)
    return fz, branches, notes


def _both_known(branches: list[CycleBranch], v: float) -> bool:
    """Stable cycles of both modes are known at V = v [m/s]."""
    return {mode for mode, *_ in cycles_at(branches, float(v))} >= {"torsional", "lateral"}


def _probe_runs(model, q: np.ndarray, vs: list[float]) -> list:
    """The probes' settled runs (:data:`.settled_runs.LARGE_STARTS`) at every V in ``vs``
    (q's other parameters), all in one batch of SIMD lanes."""
    from .settled_runs import LARGE_STARTS, PROBE_FIRST, PROBE_SIM, attractors_at

    if not vs:
        return []
    P = np.repeat(q[None, :], len(vs), axis=0)
    P[:, model.param_names.index("V")] = vs
    return attractors_at(model, P, LARGE_STARTS, PROBE_SIM, first=PROBE_FIRST)


def _unexplained(model, q: np.ndarray, v_range: tuple[float, float],
                 branches: list[CycleBranch]) -> list[float]:
    """Middles [m/s] of the (at most :data:`UNEXPLAINED_PROBES` widest) V intervals of the
    slice where the equilibrium is unstable and no branch holds a stable cycle, on a grid of
    :data:`UNEXPLAINED_GRID` velocities."""
    from ..linear.boundary import make_slices

    v = np.linspace(v_range[0], v_range[1], UNEXPLAINED_GRID)
    fz = float(q[model.param_names.index("Fz")])
    spec = make_slices(model, "V", v, "Fz", q, np.array([fz])).grid_spectra()[:, 0, :]
    open_ = ~np.all(spec.real < 0, axis=1)
    for br in branches:
        for i, _ in stable_cycle_modes(br, v):
            open_[i] = False
    runs, start = [], None
    for i, o in enumerate([*open_, False]):
        if o and start is None:
            start = i
        elif not o and start is not None:
            runs.append((v[i - 1] - v[start], 0.5 * (v[start] + v[i - 1])))
            start = None
    return [float(mid) for _, mid in sorted(runs, reverse=True)[:UNEXPLAINED_PROBES]]


def _soft_onset(model, q: np.ndarray, crossing) -> bool:
    """The Hopf point at ``crossing`` (q's other parameters) is supercritical (l1 < 0): no
    large cycle coexists with the stable equilibrium next to it, so it needs no probes of its
    own (:data:`HOPF_PROBE_OFFSET`). False when the point cannot be refined."""
    from .cycles import CycleError, nearest_hopf
    from .hopf import SUPERCRITICAL

    qv = q.copy()
    qv[model.param_names.index("V")] = crossing.value
    try:
        return nearest_hopf(model, qv, "V", abs(crossing.eigenvalue.imag)).criticality == SUPERCRITICAL
    except CycleError:
        return False


def _hopf_branch(model, q: np.ndarray, crossing, v_bounds: tuple[float, float],
                 settings: CycleSettings, notes: list[str]) -> CycleBranch:
    """The cycle branch from the Hopf point ``crossing`` (at q's V), started again with a
    smaller amplitude when its start cycle is not near the point (:data:`HOPF_START_SHIFT`)."""
    from dataclasses import replace

    from .cycles import cycle_branch

    v0, fz = crossing.value, float(q[model.param_names.index("Fz")])
    for k in range(HOPF_RETRIES + 1):
        br = cycle_branch(model, q, "V", start="hopf", lower=v_bounds[0], upper=v_bounds[1],
                          settings=settings, hopf_omega=abs(crossing.eigenvalue.imag))
        # one cycle is a branch only when it left the window at once (a point at its edge)
        far = (abs(br.parameter[0] - v0) > HOPF_START_SHIFT * v0
               or (len(br) < 2 and br.status != "bounds"))
        if not far:
            if k:
                notes.append(f"Fz = {fz:g}: the branch from the Hopf point at V = {v0:.4g} "
                             f"started with hopf_amplitude = {settings.hopf_amplitude:g} rad "
                             f"({len(br)} cycles; the larger amplitudes' start cycles lay away "
                             "from the point)")
            return br
        why = (f"its start cycle (hopf_amplitude = {settings.hopf_amplitude:g} rad) lies at V = "
               f"{br.parameter[0]:.4g} m/s" + (f" and the branch holds {len(br)} cycle"
                                                 if len(br) < 2 else ""))
        settings = replace(settings, hopf_amplitude=settings.hopf_amplitude / 10)
    notes.append(f"Fz = {fz:g}: the branch from the Hopf point at V = {v0:.4g} is not traced: {why}")
    return br


def _probe(model, q: np.ndarray, v: float, v_bounds: tuple[float, float],
           settings: CycleSettings, branches: list[CycleBranch], notes: list[str],
           outcomes: list) -> None:
    """Settled runs from large disturbances at V = v (``outcomes``: those runs, from
    :func:`_probe_runs`); a cycle no branch holds starts two new branches (up and down in
    V) from the run."""
    from .cycles import CycleError, CycleProblem, _stability, continue_cycles, start_from_simulation
    from .settled_runs import CYCLE, LIMITS, UNSETTLED

    fz = float(q[model.param_names.index("Fz")])
    qv = q.copy()
    qv[model.param_names.index("V")] = v
    seen: list = []
    for out in outcomes:
        if any(abs(out.psi_amp - o.psi_amp) <= SAME_CYCLE_RTOL * max(out.psi_amp, o.psi_amp)
               for o in seen):
            continue  # the same cycle as an earlier start's
        seen.append(out)
        near_cycle = out.kind == CYCLE or (out.kind == UNSETTLED and out.modulation < PROBE_MODULATION)
        # a settled cycle is new unless a branch cycle not certainly unstable matches it
        # (stable, or of uncertain stability: the run says which); an unsettled run unless
        # any branch cycle does, to its peaks' spread (a small torus around a known cycle)
        rtol = SAME_CYCLE_RTOL if out.kind == CYCLE else max(SAME_CYCLE_RTOL, out.modulation)
        if not near_cycle or cycles_at(branches, v, out.psi_amp, out.delta_amp,
                                       stable=out.kind == CYCLE, rtol=rtol, uncertain_stable=True):
            continue
        mode = cycle_mode(out.psi_amp, out.delta_amp)
        problem = CycleProblem(model, qv, "V", settings)
        try:
            u0, _ = start_from_simulation(problem, t_end=4.0, window=2.0, x0=out.x_end,
                                          limits=LIMITS)
        except CycleError as exc:
            notes.append(f"Fz = {fz:g}: the settled cycle at V = {v:g} ({out.text()}) gave no "
                         f"collocation start: {exc}")
            continue
        # the corrected cycle (exact amplitudes) is a branch's, with its stability (stable or
        # uncertain; or certainly unstable: the run was on a small torus or a slow transient
        # near it): the family is known
        ps, de = (problem.amplitudes(u0)[problem.state_names.index(n)] for n in
                  ("psi", "delta" if "delta" in problem.state_names else "psi"))
        if problem.size(u0) < 0.5 * settings.hopf_amplitude:
            continue  # a branch from it ends at once as reaching a Hopf point
        unstable = _stability(problem.multipliers(u0), settings.multiplier_tol)[0] > 0
        if cycles_at(branches, v, ps, de, stable=not unstable, uncertain_stable=True):
            continue
        mesh0 = problem.system.mesh.copy()
        for direction in (1.0, -1.0):
            if direction < 0:  # the first branch may have adapted the problem's mesh
                problem = CycleProblem(model, qv, "V", settings, mesh=mesh0)
            br = continue_cycles(problem, u0.copy(), direction, *v_bounds,
                                 start=f"settled run at V = {v:.6g} ({mode}, psi0 = "
                                       f"{out.start[0]:g}, delta0 = {out.start[1]:g} rad)")
            if len(br) < 2:  # ended at once (e.g. on a Hopf point): no interval of cycles
                continue
            branches.append(br)
            if br.failed:
                notes.append(f"Fz = {fz:g}: branch from the settled run at V = {v:g} ended "
                             f"'{br.status}' at V = {br.parameter[-1]:g} ({br.message})")


def segments(branch: CycleBranch, uncertain_stable: bool = False
             ) -> list[tuple[float, float, np.ndarray, np.ndarray, bool]]:
    """(V_a, V_b [m/s], psi/delta amplitudes [2] at a and b [rad], stable) of every piece of
    the branch between consecutive points (stable if both are), and between a located Hopf
    point at either end and the branch point next to it: the family grows from zero
    amplitude there, with that point's stability and mode (no bifurcation lies between a
    Hopf point and the small start cycle, nor between the last cycle and the Hopf point a
    branch ends on). ``uncertain_stable``: points of uncertain stability count as stable
    (no multiplier certainly outside the unit circle)."""
    a, V = _psi_delta(branch), branch.parameter
    st = branch.n_unstable == 0 if uncertain_stable else branch.stable
    out = [(V[i], V[i + 1], a[i], a[i + 1], bool(st[i] and st[i + 1]))
           for i in range(len(branch) - 1) if V[i] != V[i + 1]]
    for s in branch.special:
        if s.kind != "hopf" or not s.located or not len(branch) or s.index not in (0, len(branch) - 1):
            continue
        # the start's Hopf point (index 0, before the first cycle) or the end's (after the last)
        k = len(branch) - 1 if s.index == len(branch) - 1 else 0
        if s.parameter != V[k]:
            out.append((s.parameter, V[k], 0.0 * a[k], a[k], bool(st[k])))
    return out


def cycles_at(branches: list[CycleBranch], v: float, psi_amp: float | None = None,
              delta_amp: float | None = None, stable: bool = True, rtol: float = SAME_CYCLE_RTOL,
              uncertain_stable: bool = False) -> list[tuple[str, float, float]]:
    """(mode, psi amplitude, delta amplitude) [rad] of the branches' cycles at V = v,
    interpolated on the branches' :func:`segments` (stable ones only with ``stable``,
    ``uncertain_stable`` as there); with amplitudes given, only the cycles that match them
    (to ``rtol`` of the largest amplitude, or the change over the step)."""
    out = []
    for br in branches:
        for va, vb, aa, ab, st in segments(br, uncertain_stable):
            if (stable and not st) or not _within(v, va, vb).all():
                continue
            w = min(max((v - va) / (vb - va), 0.0), 1.0)
            ps, de = (1 - w) * aa + w * ab
            if psi_amp is not None:
                # tolerance: SAME_CYCLE_RTOL, or the change over the step (the linear
                # interpolation's error bound where the branch's points are far apart)
                size = max(ps, de, psi_amp, delta_amp or 0.0)
                tol = np.maximum(rtol * size, np.abs(ab - aa))
                if (abs(ps - psi_amp) > tol[0] or abs(de - (delta_amp or 0.0)) > tol[1]):
                    continue
            out.append((cycle_mode(ps, de), float(ps), float(de)))
    return out


def cycle_mode(psi_amp: float, delta_amp: float) -> str:
    """A cycle's mode from its own amplitudes [rad]: ``torsional`` if it is rotational-dominant
    by the maps' rule (:func:`..nonlinear.metrics.dominant_class`, psi_amp >= delta_amp),
    else ``lateral``. Every cycle is named so (branch points, settled runs): a branch keeps
    no mode of its own, since its cycles may change type along it."""
    from ..nonlinear.metrics import dominant_class

    return "torsional" if dominant_class(psi_amp, delta_amp) == "rotational-dominant" else "lateral"


def _within(v, a: float, b: float) -> np.ndarray:
    """v [m/s] between a and b, ends included to :data:`COVER_RTOL` (a branch that left the
    window ends with a point placed on its edge only to rounding: it covers the edge)."""
    lo, hi = min(a, b), max(a, b)
    tol = COVER_RTOL * max(abs(lo), abs(hi), 1.0)
    v = np.asarray(v, dtype=float)
    return (v >= lo - tol) & (v <= hi + tol)


def _psi_delta_names(branch: CycleBranch) -> tuple[str, str]:
    """("psi", "delta"), or ("psi", "psi") for a model without the lateral DoF."""
    return "psi", "delta" if "delta" in branch.state_names else "psi"


def _psi_delta(branch: CycleBranch) -> np.ndarray:
    """psi and delta amplitudes [m, 2] of the branch's points (psi twice without delta)."""
    return branch.amplitudes[:, [branch.state_names.index(n) for n in _psi_delta_names(branch)]]


def stable_cycle_modes(branch: CycleBranch, v: np.ndarray) -> list[tuple[int, str]]:
    """(index into ``v``, mode) of every stable cycle of the branch at the velocities ``v``
    [m/s]: amplitudes interpolated on its stable :func:`segments`, each cycle named by
    :func:`cycle_mode`."""
    out = []
    for va, vb, aa, ab, st in segments(branch):
        if not st:
            continue
        idx = np.flatnonzero(_within(v, va, vb))
        w = np.clip((v[idx] - va) / (vb - va), 0.0, 1.0)
        amps = (1 - w)[:, None] * aa + w[:, None] * ab
        out += [(int(k), cycle_mode(ps, de)) for k, (ps, de) in zip(idx, amps, strict=True)]
    return sorted(set(out))


@dataclass
class StabilityAtlas:
    """Curves, special points and regions of one (V, Fz) window (see module docstring)."""

    model: str
    model_hash: str
    params: dict[str, float]
    v: np.ndarray  # [n_v] m/s
    fz: np.ndarray  # [n_slices] N
    regions: np.ndarray  # [n_v, n_slices] codes into REGIONS
    hopf_curves: list[dict]  # V, Fz, l1, criticality, mode arrays per curve
    fold_curves: list[dict]  # V, Fz arrays per curve, status
    special: list[dict]  # kind, V, Fz (GH, double Hopf, LPC, NS, PD points)
    notes: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    branches: list[CycleBranch] = field(default_factory=list, repr=False)
    shimmy_map: object = None
    references: dict = field(default_factory=dict)  # label -> (V, Fz) curves
    verification: dict = field(default_factory=dict)  # settled_runs.verify_atlas's record
    #: the region labels (index = stored code), for code that must not import this module
    region_names: ClassVar[tuple[str, ...]] = REGIONS

    def labels(self) -> np.ndarray:
        return np.array(REGIONS, dtype=object)[self.regions]

    def counts(self) -> dict[str, int]:
        lab = self.labels().ravel().tolist()
        return {r: lab.count(r) for r in REGIONS if r in lab}

    def summary(self) -> str:
        lines = [f"{self.model}: atlas of V in [{self.v[0]:g}, {self.v[-1]:g}] m/s x Fz in "
                 f"[{self.fz[0]:g}, {self.fz[-1]:g}] N ({len(self.fz)} slices)"]
        modes = list(dict.fromkeys(c["mode"] for c in self.hopf_curves))
        for mode in modes:
            pieces = [c for c in self.hopf_curves if c["mode"] == mode]
            lines.append(f"  Hopf curve ({mode}): {len(pieces)} piece(s) in the window")
            for c in pieces:
                lines.append(f"    piece {c.get('piece', 1)}: {len(c['V'])} points, V "
                             f"{np.min(c['V']):.4g}..{np.max(c['V']):.4g} m/s, Fz "
                             f"{np.min(c['Fz']) / 1e3:.4g}..{np.max(c['Fz']) / 1e3:.4g} kN; ends: "
                             + " / ".join(c.get("ends", [])))
                for g in c.get("segments", []):
                    lines.append(f"      {g['criticality']}: V {g['V'][0]:.4g} -> {g['V'][1]:.4g} "
                                 f"m/s, Fz {g['Fz'][0] / 1e3:.4g} -> {g['Fz'][1] / 1e3:.4g} kN")
        for s in self.special:
            if s["kind"] in ("generalized Hopf", "double Hopf", "zero-Hopf"):
                extra = (f", {s['frequency_Hz']:.4g} Hz" if "frequency_Hz" in s else "") + (
                    f" and {s['other_frequency_Hz']:.4g} Hz" if s["kind"] == "double Hopf"
                    and "other_frequency_Hz" in s else "")
                lines.append(f"  {s['kind']} point: V = {s['V']:.5g} m/s, Fz = {s['Fz'] / 1e3:.5g} kN"
                             + extra + ("" if s.get("converged", True) else " (NOT converged)"))
        lines.append(f"  fold-of-cycles curves: {len(self.fold_curves)}")
        for fc in self.fold_curves:
            V, F = np.asarray(fc["V"]), np.asarray(fc["Fz"])
            mesh = (f"; mesh error <= {max(fc['mesh_error']):.2g} (ntst {min(fc['ntst'])}-"
                    f"{max(fc['ntst'])})" if fc.get("mesh_error") else "")
            lines.append(f"    {fc.get('mode', 'cycle')} folds: {len(V)} points, V {V.min():.4g}.."
                         f"{V.max():.4g} m/s, Fz {F.min() / 1e3:.4g}..{F.max() / 1e3:.4g} kN; ends: "
                         + " / ".join(fc.get("ends", fc["status"])) + mesh)
        kinds: dict[str, int] = {}
        for s in self.special:
            if s["kind"] in ("LPC", "PD", "NS"):
                kinds[s["kind"]] = kinds.get(s["kind"], 0) + 1
        if kinds:
            lines.append("  on the slices: " + ", ".join(f"{k} x{n}" for k, n in kinds.items()))
        lines.append("  regions (grid points): " + ", ".join(f"{k} {n}" for k, n in
                                                          self.counts().items()))
        if self.verification:
            from .settled_runs import verification_lines

            lines += verification_lines(self.verification)
        lines.append("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.timings.items()))
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    # --- files ---------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """NetCDF: the region grid, with curves, points, parameters and hash as attributes."""
        import xarray as xr

        from ..nonlinear.file_attrs import cf_globals, encoding

        path = Path(path)
        region = {"long_name": "stability region of the grid point", "labels": json.dumps(REGIONS),
                  "flag_values": np.arange(len(REGIONS), dtype=np.int64),
                  "flag_meanings": " ".join(r.replace(" ", "_") for r in REGIONS)}
        ds = xr.Dataset(
            {"region": (("V", "Fz"), self.regions.astype(np.int64), region)},
            coords={"V": ("V", self.v, {"long_name": "forward velocity", "units": "m/s"}),
                    "Fz": ("Fz", self.fz, {"long_name": "vertical force on the gear", "units": "N"})},
            attrs={**cf_globals(f"stability atlas of {self.model}"),
                   "model": self.model, "model_hash": self.model_hash,
                   "hopf_curves": json.dumps(_jsonable(self.hopf_curves)),
                   "fold_curves": json.dumps(_jsonable(self.fold_curves)),
                   "special": json.dumps(_jsonable(self.special)),
                   "notes": json.dumps(self.notes), "timings": json.dumps(self.timings),
                   "references": json.dumps(_jsonable(self.references)),
                   "verification": json.dumps(_jsonable(self.verification)),
                   **{f"p_{k}": float(v) for k, v in self.params.items()}})
        ds.to_netcdf(path, engine="h5netcdf", encoding=encoding(ds))
        return path

    @classmethod
    def load(cls, path: str | Path) -> StabilityAtlas:
        from ..nonlinear.file_attrs import read_dataset

        ds = read_dataset(path)
        a = ds.attrs

        def arrays(items):
            return [{k: (np.asarray(v) if k in ("V", "Fz", "l1", "period") else v) for k, v in d.items()}
                    for d in items]

        refs = {k: tuple(np.asarray(x) for x in v) for k, v in json.loads(a["references"]).items()}
        return cls(a["model"], a["model_hash"],
                   {k[2:]: float(v) for k, v in a.items() if k.startswith("p_")},
                   ds["V"].values, ds["Fz"].values, ds["region"].values,
                   arrays(json.loads(a["hopf_curves"])), arrays(json.loads(a["fold_curves"])),
                   json.loads(a["special"]), json.loads(a["notes"]), json.loads(a["timings"]),
                   references=refs, verification=json.loads(a.get("verification", "{}")))

    def plot(self, path: str | Path | None = None, title: str = ""):
        from ..figures.bifurcation_figures import plot_atlas

        return plot_atlas(self, path, title=title)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _hopf_curves(model, p: np.ndarray, v_range, fz_range, scan: int, notes: list[str]) -> list:
    """Every piece of every Hopf curve in the window: :func:`.hopf_result.hopf_analysis`
    seeded at ``scan`` velocities and along both Fz edges."""
    from .hopf_result import hopf_analysis

    res = hopf_analysis(model, np.linspace(v_range[0], v_range[1], scan), "V", "Fz", p,
                        fz_range, edges=True)
    notes += res.notes
    return res.curves


def _edge(v: float, fz: float, v_range, fz_range) -> str:
    """The window edge a curve end lies on ('' if none)."""
    for name, x, (lo, hi), unit, f in (("V", v, v_range, "m/s", 1.0), ("Fz", fz, fz_range, "kN", 1e-3)):
        for b in (lo, hi):
            if abs(x - b) <= 1e-6 * (hi - lo):
                return f"{name} = {b * f:g} {unit}"
    return ""


def _pieces(curves, v_range, fz_range) -> list[dict]:
    """The atlas's record of each curve piece: arrays, its curve (mode), ends, segments."""
    out, count = [], {}
    for c in curves:
        mode = _main_mode(c.mode)
        count[mode] = count.get(mode, 0) + 1
        ends = []
        for k, (st, msg) in zip((0, -1), zip(c.status, c.messages, strict=True), strict=True):
            edge = _edge(c.along_values[k], c.locate_values[k], v_range, fz_range)
            ends.append(f"{edge} edge" if st == "bounds" and edge else f"{st}" + (f" ({msg})" if msg else ""))
        segments = []
        start = 0
        for i in range(1, len(c) + 1):
            if i == len(c) or c.criticality[i] != c.criticality[start]:
                j = min(i, len(c) - 1)
                segments.append({"criticality": c.criticality[start],
                                 "V": [float(c.along_values[start]), float(c.along_values[j])],
                                 "Fz": [float(c.locate_values[start]), float(c.locate_values[j])]})
                start = i
        out.append({"V": c.along_values, "Fz": c.locate_values, "l1": c.l1,
                    "criticality": list(c.criticality), "mode": mode, "piece": count[mode],
                    "ends": ends, "segments": segments, "failed": bool(c.failed)})
    return out


def classify(model, p: np.ndarray, v: np.ndarray, fz: np.ndarray,
             slices: dict[float, list[CycleBranch]]) -> np.ndarray:
    """Region codes [n_v, n_fz] from the linear stability and the stable cycle intervals."""
    from ..linear.boundary import make_slices

    st = make_slices(model, "V", v, "Fz", p, fz).grid_spectra()  # [n_v, n_fz, n]
    eq_stable = np.all(st.real < 0, axis=2)
    out = np.full((len(v), len(fz)), REGIONS.index("not computed"))
    for j, f in enumerate(fz):
        stable_modes = [set() for _ in v]  # modes, not branches: a branch found twice counts once
        for br in slices.get(float(f), []):
            for i, mode in stable_cycle_modes(br, v):
                stable_modes[i].add(mode)
        for i in range(len(v)):
            modes = sorted(stable_modes[i])
            if eq_stable[i, j]:
                out[i, j] = REGIONS.index("bistable" if modes else "stable")
            elif len(modes) >= 2:
                out[i, j] = REGIONS.index("two stable cycles")
            elif modes:
                out[i, j] = REGIONS.index("lateral shimmy" if modes[0] == "lateral"
                                          else "torsional shimmy")
            else:
                out[i, j] = REGIONS.index("no stable state found")
    return out


def stability_atlas(model, p, v_range: tuple[float, float] = (5.0, 100.0),
                    fz_range: tuple[float, float] = (1e4, 2e5), n_slices: int = 12,
                    n_v: int = 200, settings: CycleSettings | None = None, workers: int = 1,
                    shimmy_map=None, references: dict | None = None,
                    fold_curves: bool = True, progress: bool = False, hopf_scan: int = HOPF_SCAN,
                    probes: int = PROBES, verify: int = 0, backend=None) -> StabilityAtlas:
    """The :class:`StabilityAtlas` of ``model`` at parameters ``p`` in the (V, Fz) window.

    ``hopf_scan``: velocities of the Hopf boundary scan (besides both Fz edges);
    ``probes``: velocities per slice with large-disturbance settled runs (0: Hopf branches
    only); ``verify``: grid points per region checked by multi-start time integration
    (:func:`.settled_runs.verify_atlas`). ``workers`` > 1 computes the slices on local
    processes; ``backend``: a :mod:`..nonlinear.sweep_backends` backend instead (e.g. dask).
    ``shimmy_map``: a :class:`ShimmyMap` of the window drawn beneath; ``references``: label
    -> (V, Fz) curves (e.g. the linear5 boundary) drawn for comparison.
    """
    from ..nonlinear.maps import manifest_path
    from ..nonlinear.sweep_backends import ChunkFailure, make_backend
    from .cycles import CycleSettings

    if not (0 < v_range[0] < v_range[1]):
        raise ValueError(f"v_range = {v_range} must satisfy 0 < V_min < V_max [m/s]")
    if not (0 <= fz_range[0] < fz_range[1]):
        raise ValueError(f"fz_range = {fz_range} must satisfy 0 <= Fz_min < Fz_max [N]")
    if n_slices < 2 or n_v < 2:
        raise ValueError(f"n_slices = {n_slices} and n_v = {n_v} must be >= 2")
    if hopf_scan < 2 or probes < 0 or verify < 0:
        raise ValueError(f"hopf_scan = {hopf_scan} must be >= 2, probes = {probes} and "
                         f"verify = {verify} >= 0")
    settings = settings or CycleSettings(ntst=30, h0=0.05, h_max=0.4, max_steps=200)
    p = np.asarray(p, dtype=float)
    notes: list[str] = []
    timings = {}
    t0 = time.perf_counter()
    curves = _hopf_curves(model, p, v_range, fz_range, hopf_scan, notes)
    timings["Hopf curves"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fz = np.linspace(fz_range[0], fz_range[1], n_slices)
    slices: dict[float, list[CycleBranch]] = {float(f): [] for f in fz}
    own = backend is None
    backend = make_backend(workers) if own else backend
    chunks = [(j, p, float(f), v_range, settings, probes) for j, f in enumerate(fz)]
    try:
        for j, outcome in _progress(backend.run(_slice_task, manifest_path(model), chunks),
                                    progress, len(chunks)):
            if isinstance(outcome, ChunkFailure):
                notes.append(f"Fz = {fz[j]:g}: the slice failed: {outcome.message}")
                continue
            f, brs, more = outcome
            slices[float(f)] = brs
            notes += more
    finally:
        if own:
            backend.close()
    timings["cycle slices"] = time.perf_counter() - t0
    special = []
    for c in curves:
        for s in c.special:
            special.append({"kind": s.kind, "V": s.along, "Fz": s.locate, "converged": s.converged,
                            "frequency_Hz": s.omega / (2 * np.pi),
                            "other_frequency_Hz": s.other_omega / (2 * np.pi)})
    special = _unique_special(special)
    lpcs = []
    for f in map(float, fz):
        for br in slices[f]:
            for s in br.special:
                if s.kind in ("LPC", "PD", "NS"):
                    ps, de = (s.amplitudes[br.state_names.index(n)] for n in _psi_delta_names(br))
                    special.append({"kind": s.kind, "V": s.parameter, "Fz": f,
                                    "mode": cycle_mode(ps, de)})
                    if s.kind == "LPC" and s.located:
                        lpcs.append((br, s, f))
    t0 = time.perf_counter()
    folds = _fold_curves(model, lpcs, v_range, fz_range, notes) if fold_curves else []
    timings["fold curves"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    v = np.linspace(v_range[0], v_range[1], n_v)
    regions = classify(model, p, v, fz, slices)
    timings["regions"] = time.perf_counter() - t0
    atlas = StabilityAtlas(model.name, model.hash, dict(zip(model.param_names, map(float, p),
                                                            strict=True)),
                           v, fz, regions, _pieces(curves, v_range, fz_range), folds, special,
                           notes, timings, [b for f in fz for b in slices[float(f)]], shimmy_map,
                           dict(references or {}))
    if verify:
        from .settled_runs import verify_atlas

        t0 = time.perf_counter()
        atlas.verification = verify_atlas(model, atlas, verify)
        timings["verification"] = time.perf_counter() - t0
    return atlas


def _unique_special(special: list[dict]) -> list[dict]:
    """A double-Hopf point found on both of its curves is listed once (1e-6 relative)."""
    out: list[dict] = []
    for s in special:
        if not any(o["kind"] == s["kind"] and abs(o["V"] - s["V"]) <= 1e-6 * abs(s["V"])
                   and abs(o["Fz"] - s["Fz"]) <= 1e-6 * max(abs(s["Fz"]), 1.0) for o in out):
            out.append(s)
    return out


def _main_mode(modes: list[str]) -> str:
    return max(set(modes), key=modes.count) if modes else ""


def _fold_curves(model, lpcs: list, v_range, fz_range, notes: list[str]) -> list[dict]:
    """Fold-of-cycles curves in (V, Fz), one per fold: from every LPC of the slices inside the
    window that no computed curve holds (:func:`_on_fold_curve`), continued both ways to the
    window's edges or :data:`FOLD_MAX_STEPS` steps; an end inside the window is a note with
    its reason. A curve lying wholly on another is dropped (:func:`_drop_covered`)."""
    from .cycle_folds import fold_curve
    from .cycles import CycleSettings

    tol = CycleSettings().mesh_tol  # fold_curve's (its settings' default)
    folds: list[dict] = []
    for br, s, f in lpcs:
        if not v_range[0] <= s.parameter <= v_range[1]:
            continue  # an LPC below the window (the slices' branches start from V_SEARCH_MIN)
        if any(_on_fold_curve(fc, s.parameter, f, s.period, v_range, fz_range) for fc in folds):
            continue
        fc = fold_curve(model, br, s, "Fz", fz_range, v_range, max_steps=FOLD_MAX_STEPS,
                        tol=FOLD_TOL)
        ps, de = (s.amplitudes[br.state_names.index(n)] for n in _psi_delta_names(br))
        rec = {"V": fc.first_values, "Fz": fc.second_values, "period": fc.period,
               "status": list(fc.status), "mode": cycle_mode(ps, de),
               "start": [float(s.parameter), f], "ends": [],
               "mesh_error": fc.mesh_error.tolist(), "ntst": fc.ntst.tolist()}
        if fc.max_mesh_error > FOLD_MESH_SLACK * tol:
            k = int(np.argmax(fc.mesh_error))
            notes.append(f"fold curve ({rec['mode']}) from the LPC at V = {s.parameter:.4g} m/s, "
                         f"Fz = {f / 1e3:.4g} kN: its mesh error estimate reaches "
                         f"{fc.max_mesh_error:.2g} (mesh_tol {tol:g}) at V = {fc.first_values[k]:.4g} "
                         f"m/s, Fz = {fc.second_values[k] / 1e3:.4g} kN (ntst {fc.ntst[k]}): there "
                         "the curve is less accurate than the branches")
        for k, (st, msg) in zip((0, -1), zip(fc.status, fc.messages, strict=True), strict=True):
            v_end, f_end = float(fc.first_values[k]), float(fc.second_values[k])
            edge = _edge(v_end, f_end, v_range, fz_range)
            if st == "bounds" and edge:
                rec["ends"].append(f"{edge} edge")
                continue
            why = (f"the step limit ({FOLD_MAX_STEPS} steps per direction)" if st == "max_steps"
                   else st + (f" ({msg})" if msg else ""))
            rec["ends"].append(f"stopped at V = {v_end:.4g} m/s, Fz = {f_end / 1e3:.4g} kN: {why}")
            if st != "closed":
                notes.append(f"fold curve ({rec['mode']}) from the LPC at V = {s.parameter:.4g} m/s, "
                             f"Fz = {f / 1e3:.4g} kN stopped inside the window at V = {v_end:.4g} "
                             f"m/s, Fz = {f_end / 1e3:.4g} kN: {why}")
        folds.append(rec)
    folds = _drop_covered(folds, v_range, fz_range, notes)
    _broken_curves(folds, v_range, fz_range, notes)
    return folds


def _broken_curves(folds: list[dict], v_range, fz_range, notes: list[str]) -> None:
    """A note for every two fold curves that stopped inside the window within
    2 x :data:`FOLD_SAME_TOL` of each other: one curve, broken where both failed."""
    ends = [(k, e, np.array([fc["V"][e] / np.ptp(v_range), fc["Fz"][e] / np.ptp(fz_range)]))
            for k, fc in enumerate(folds) for e, text in zip((0, -1), fc["ends"], strict=True)
            if text.startswith("stopped")]
    for a in range(len(ends)):
        for b in range(a + 1, len(ends)):
            (k, e, x), (k2, _, x2) = ends[a], ends[b]
            if k == k2 or np.hypot(*(x - x2)) > 2 * FOLD_SAME_TOL:
                continue
            f, g = folds[k], folds[k2]
            dv, df = np.ptp(v_range) * abs(x[0] - x2[0]), np.ptp(fz_range) * abs(x[1] - x2[1])
            notes.append(f"fold curves from the LPCs at V = {f['start'][0]:.4g} m/s, Fz = "
                         f"{f['start'][1] / 1e3:.4g} kN and at V = {g['start'][0]:.4g} m/s, Fz = "
                         f"{g['start'][1] / 1e3:.4g} kN stop {dv:.2g} m/s and {df / 1e3:.2g} kN "
                         f"apart (V = {f['V'][e]:.4g} m/s, Fz = {f['Fz'][e] / 1e3:.4g} kN): one "
                         "curve, not continued through the point where both failed")


def _polyline_distance(fc: dict, v: float, fz: float, v_range, fz_range) -> tuple[float, float]:
    """Distance of (v, fz) from the polyline of curve ``fc`` (V and Fz in units of the
    window's widths) and the curve's period interpolated at the nearest point [s]."""
    P = np.column_stack([np.asarray(fc["V"]) / np.ptp(v_range), np.asarray(fc["Fz"]) / np.ptp(fz_range)])
    x = np.array([v / np.ptp(v_range), fz / np.ptp(fz_range)])
    T = np.asarray(fc.get("period", np.full(len(P), np.nan)), dtype=float)
    if len(P) == 1:
        return float(np.hypot(*(x - P[0]))), float(T[0])
    a, d = P[:-1], np.diff(P, axis=0)
    t = np.clip(np.einsum("ij,ij->i", x - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300),
                0.0, 1.0)
    dist = np.hypot(*(a + t[:, None] * d - x).T)
    k = int(np.argmin(dist))
    return float(dist[k]), float((1 - t[k]) * T[k] + t[k] * T[k + 1])


def _on_fold_curve(fc: dict, v: float, fz: float, period: float, v_range, fz_range) -> bool:
    """The fold at (v, fz) with this period [s] is one of curve ``fc``'s (:data:`FOLD_SAME_TOL`,
    :data:`FOLD_PERIOD_RTOL`; a curve without periods, read from an old file, by place only)."""
    dist, T = _polyline_distance(fc, v, fz, v_range, fz_range)
    return dist <= FOLD_SAME_TOL and not abs(T - period) > FOLD_PERIOD_RTOL * period


def _drop_covered(folds: list[dict], v_range, fz_range, notes: list[str]) -> list[dict]:
    """The curves without those whose every point lies on a longer one (the same fold
    reached from two slices' LPCs, or a piece of a curve computed whole later)."""
    keep = []
    for k, fc in enumerate(folds):
        covered = next((o for j, o in enumerate(folds) if (len(o["V"]), j) > (len(fc["V"]), k)
                        and all(_on_fold_curve(o, v, f, T, v_range, fz_range)
                                for v, f, T in zip(fc["V"], fc["Fz"], fc["period"], strict=True))),
                       None)
        if covered is None:
            keep.append(fc)
        else:
            notes.append(f"fold curve from the LPC at V = {fc['start'][0]:.4g} m/s, Fz = "
                         f"{fc['start'][1] / 1e3:.4g} kN dropped: every point lies on the curve "
                         f"from V = {covered['start'][0]:.4g} m/s, Fz = {covered['start'][1] / 1e3:.4g} kN")
    return keep


def _progress(items, progress: bool, total: int):
    if not progress:
        return items
    from tqdm import tqdm

    return tqdm(items, desc="cycle slices", unit="slice", leave=False, total=total)
