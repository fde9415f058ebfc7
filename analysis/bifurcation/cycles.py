"""Limit-cycle branches: start, one-parameter continuation, Floquet stability, LPC/PD/NS points.

A branch is started either

* from a **Hopf point** of the free parameter: the small cycle x* + eps Re(q e^{i w t}),
  T = 2 pi / w, is corrected with the amplitude of its projection on the eigenvector fixed
  (eps is the psi amplitude, ``hopf_amplitude``) and the parameter free, so a sub- or
  supercritical start both converge; or
* from a **settled time-integration cycle**: ``simulate`` with the full record, the period
  between the last two upward mean crossings of psi, the states interpolated onto the mesh,
  then Newton at the fixed parameter.

It is then continued by pseudo-arclength (:mod:`.continuation`, sparse Newton on the
collocation system of :mod:`.collocation`), with the phase reference moved to every
accepted point. At every point the Floquet multipliers are computed; the branch reports
folds of cycles (LPC: the parameter turns), period doubling (a real multiplier through -1)
and torus (Neimark-Sacker: a complex pair through the unit circle) points, each located on
the branch. A corrector failure ends the branch with its status and the last good point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import continuation as cont
from .collocation import (
    DEFAULT_NCOL,
    DEFAULT_NTST,
    CollocationError,
    CollocationSystem,
    floquet_multipliers,
    make_system,
    newton,
)
from .cycle_result import CycleBranch, SpecialPoint

HOPF_FLIP = "passed through a Hopf point (the cycle shrank to the equilibrium)"
HOPF_SMALL = "reached a Hopf point (cycle amplitude below hopf_amplitude / 2)"
HOPF_BOUNCE = "touched a Hopf point (the cycle shrank to < 5 % of its largest size and grew again)"
HOPF_ENDS = (HOPF_FLIP, HOPF_SMALL, HOPF_BOUNCE)


class CycleError(RuntimeError):
    """A cycle branch could not be started (no cycle found at the start)."""


@dataclass(frozen=True)
class CycleSettings:
    """Discretization and continuation settings of a cycle branch.

    ntst, ncol: mesh intervals and Gauss points per interval; h0, h_min, h_max: arclength
    steps in scaled units (a unit is roughly the start cycle's size in x, its period in T and
    ``param_scale`` in the parameter); max_steps: points after the start; tol: corrector
    max|G|; start_tol: Newton step tolerance of the start cycle (relative);
    hopf_amplitude: psi (or delta) amplitude [rad] of the start cycle at a Hopf point;
    param_scale: parameter change [SI] counted as one arclength unit (default: |value|, at
    least 1); multiplier_tol: |mu| > 1 + tol counts as unstable (raised to 10 x the trivial
    multiplier's error where that is larger).
    """

    ntst: int = DEFAULT_NTST
    ncol: int = DEFAULT_NCOL
    h0: float = 0.02
    h_min: float = 1e-6
    h_max: float = 0.2
    max_steps: int = 100
    tol: float = 1e-9
    start_tol: float = 1e-10
    hopf_amplitude: float = 1e-3
    param_scale: float | None = None
    multiplier_tol: float = 1e-6

    def __post_init__(self) -> None:
        if self.ntst < 4:
            raise ValueError(f"ntst = {self.ntst} is outside its valid range [4, inf)")
        if not 1 <= self.ncol <= 7:
            raise ValueError(f"ncol = {self.ncol} is outside its valid range [1, 7]")
        if self.max_steps < 1:
            raise ValueError(f"max_steps = {self.max_steps} is outside its valid range [1, inf)")
        if not 0 < self.hopf_amplitude < 0.5:
            raise ValueError(f"hopf_amplitude = {self.hopf_amplitude} rad is outside (0, 0.5)")
        if self.param_scale is not None and not self.param_scale > 0:
            raise ValueError(f"param_scale = {self.param_scale} is outside (0, inf)")

    def continuation(self) -> cont.ContinuationSettings:
        return cont.ContinuationSettings(h0=self.h0, h_min=self.h_min, h_max=self.h_max,
                                         max_steps=self.max_steps, tol=self.tol)


class CycleProblem:
    """The collocation system of one model at base parameters ``p`` with ``free`` varying.

    ``residual(u)``/``jacobian(u)`` (u = [nodes, T, q]) use the current phase reference
    ``ref``; Jacobian, Floquet multipliers and amplitudes of the last points are cached.
    """

    def __init__(self, model, p, free: str, settings: CycleSettings | None = None,
                 mesh=None, state_names=None):
        self.model = model
        self.settings = settings or CycleSettings()
        self.p = np.asarray(p, dtype=float).copy()
        names = list(getattr(model, "param_names", []))
        if names and free not in names:
            raise ValueError(f"free parameter {free!r} is not a parameter of {model.name}; "
                             f"its parameters are {names}")
        self.free = free
        self.i_free = names.index(free) if names else int(free)
        self.state_names = list(state_names or model.state_names)
        self.n = len(self.state_names)
        rot = [self.state_names.index(k) for k in ("psi", "delta") if k in self.state_names]
        self.rotations = rot or list(range(self.n))  # the DoF whose amplitude sizes a cycle
        self.system: CollocationSystem = make_system(
            model, self.n, self.settings.ntst, self.settings.ncol, self.i_free, mesh)
        self.ref: np.ndarray | None = None
        self._jac: dict[bytes, object] = {}       # (u, ref) -> Jacobian; the last few points
        self._mu: dict[bytes, np.ndarray] = {}    # u -> multipliers (the monodromy has no ref)

    # --- the equations -------------------------------------------------------------------
    def residual(self, u: np.ndarray) -> np.ndarray:
        return self.system.residual(u, self.p, self.ref)

    def jacobian(self, u: np.ndarray):
        key = np.asarray(u, dtype=float).tobytes() + self.ref.tobytes()
        if key not in self._jac:
            if len(self._jac) > 8:
                self._jac.clear()
            self._jac[key] = self.system.jacobian(u, self.p, self.ref)
        return self._jac[key]

    def multipliers(self, u: np.ndarray) -> np.ndarray:
        """Floquet multipliers at u, the trivial one (closest to 1) first (computed once per
        point of a branch: the monitors and the branch result share them)."""
        key = np.asarray(u, dtype=float).tobytes()
        if key not in self._mu:
            if len(self._mu) > 1024:
                self._mu.clear()
            self._mu[key] = floquet_multipliers(self.system, u, self.p)
        return self._mu[key]

    def set_reference(self, u: np.ndarray) -> None:
        self.ref = np.asarray(u, dtype=float).copy()

    # --- views of a point ----------------------------------------------------------------
    def period(self, u: np.ndarray) -> float:
        return float(u[self.system.n_x])

    def parameter(self, u: np.ndarray) -> float:
        return float(u[-1])

    def profile(self, u: np.ndarray, per_interval: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """(s [k], x [k, n]) on a fine grid of one period (s in [0, 1))."""
        s = np.linspace(0.0, 1.0, self.system.ntst * per_interval, endpoint=False)
        return s, self.system.evaluate(u, s)

    def amplitudes(self, u: np.ndarray) -> np.ndarray:
        """Half peak-to-peak of every state over the cycle [state units]."""
        x = self.profile(u)[1]
        return 0.5 * (x.max(axis=0) - x.min(axis=0))

    def size(self, u: np.ndarray) -> float:
        """The larger amplitude of psi and delta [rad] (of all states for other models)."""
        return float(np.max(self.amplitudes(u)[self.rotations]))

    def correlation(self, u: np.ndarray, v: np.ndarray) -> float:
        """L2 product over one period of the deviations of two cycles from their means."""
        w = self.system.l2_weights()[..., None]
        a, b = self.system.states(u), self.system.states(v)
        a = a - np.sum(w * a, axis=(0, 1))
        b = b - np.sum(w * b, axis=(0, 1))
        sc = np.maximum(np.abs(b).max(axis=(0, 1)), 1e-300)
        return float(np.sum(w * (a / sc) * (b / sc)))

    def scale(self, u: np.ndarray, state_scale: np.ndarray) -> np.ndarray:
        """Continuation scale of u: RMS-per-node state scales, period, parameter."""
        nodes = self.system.ntst * (self.system.ncol + 1)
        xs = np.tile(np.maximum(state_scale, 1e-12), nodes) * math.sqrt(nodes)
        ps = self.settings.param_scale or max(abs(self.parameter(u)), 1.0)
        return np.concatenate([xs, [self.period(u), ps]])


# --- starting a branch -------------------------------------------------------------------
def start_at_hopf(problem: CycleProblem, hopf, amplitude: float | None = None) -> np.ndarray:
    """A corrected small cycle (u) next to a Hopf point (:class:`.hopf.HopfPoint`).

    The projection of the cycle's deviation from the equilibrium onto the eigenvector
    orbit v(s) = Re(q e^{2 pi i s}) is fixed to ``amplitude`` [rad] (q scaled so that the
    larger of |q_psi|, |q_delta| is 1), with the parameter free.
    """
    sysm = problem.system
    amplitude = amplitude or problem.settings.hopf_amplitude
    p = np.array(hopf.p, dtype=float)
    value = float(p[problem.i_free])
    rot = problem.rotations
    q = hopf.q / hopf.q[rot[int(np.argmax(np.abs(hopf.q[rot])))]]
    s = sysm.times()
    V = np.real(q[None, None, :] * np.exp(2j * np.pi * s)[..., None])
    u0 = sysm.pack(hopf.x[None, None, :] + amplitude * V, 2 * np.pi / hopf.omega, value)
    problem.set_reference(u0)
    w = sysm.l2_weights()[..., None] * V
    row = np.concatenate([w.ravel(), [0.0, 0.0]])
    target = float(row @ u0)
    try:
        u, _, _ = newton(sysm, u0, p, problem.ref, extra=(row, target), fix_q=False,
                         tol=problem.settings.start_tol, max_iter=20)
    except CollocationError as exc:
        raise CycleError(f"no cycle next to the Hopf point {problem.free} = {value:.6g}: "
                         f"{exc}") from None
    problem.set_reference(u)
    return u


def period_from_samples(t: np.ndarray, psi: np.ndarray) -> tuple[float, int, int]:
    """(period [s], i0, i1) between the last two upward crossings of psi's mean.

    Raises :class:`CycleError` when psi crosses its mean fewer than three times.
    """
    c = psi - psi.mean()
    up = np.flatnonzero((c[:-1] < 0) & (c[1:] >= 0))
    if up.size < 3:
        raise CycleError("the response does not oscillate in the final window (fewer than 3 "
                         "upward mean crossings of psi)")
    tc = t[up] - c[up] * (t[up + 1] - t[up]) / (c[up + 1] - c[up])
    return float(tc[-1] - tc[-2]), int(up[-2]), int(up[-1] + 1)


def start_from_simulation(problem: CycleProblem, t_end: float = 30.0, window: float = 2.0,
                          psi0: float = 0.02, x0=None) -> tuple[np.ndarray, object]:
    """A corrected cycle (u) from a settled run at the problem's parameters, and the run.

    The run uses the shimmy protocol (``simulate``: psi(0) = ``psi0`` [rad], ``t_end`` [s])
    with the full record over its last ``window`` seconds.
    """
    from ..nonlinear.simulate import SimulationOptions, simulate

    opts = SimulationOptions(t_end=t_end, window=window, psi0=psi0, reltol=1e-9, abstol=1e-11,
                             sample_rate=2000.0)
    run = simulate(problem.model, problem.p, opts, x0=x0)
    if run.status != "ok":
        raise CycleError(f"the time integration ended '{run.status}': {run.message}")
    w = run.window_mask()
    t, x = run.t[w], run.x[:, w]
    ipsi = problem.state_names.index("psi")
    T, i0, i1 = period_from_samples(t, x[ipsi])
    if 0.5 * np.ptp(x[ipsi]) < 1e-6:
        raise CycleError("the response settled to the equilibrium (psi amplitude < 1e-6 rad)")
    sysm = problem.system
    X = sysm.from_samples(t[i0:i1 + 1], x[:, i0:i1 + 1].T, T)
    u0 = sysm.pack(X, T, problem.p[problem.i_free])
    problem.set_reference(u0)
    try:
        u, _, _ = newton(sysm, u0, problem.p, problem.ref, tol=problem.settings.start_tol,
                         max_iter=20)
    except CollocationError as exc:
        raise CycleError(f"the simulated cycle did not converge on the mesh: {exc}") from None
    problem.set_reference(u)
    return u, run


# --- continuation ------------------------------------------------------------------------
def _n_unstable(mu: np.ndarray, tol: float) -> int:
    tol = max(tol, 10 * abs(mu[0] - 1.0))
    return int(np.sum(np.abs(mu[1:]) > 1 + tol))


def _pd_monitor(mu: np.ndarray) -> float:
    return float(np.real(np.prod(mu[1:] + 1.0)))


def _ns_monitor(mu: np.ndarray) -> float:
    m = mu[1:]
    out = 1.0 + 0j
    for i in range(len(m)):
        for j in range(i + 1, len(m)):
            out *= m[i] * m[j] - 1.0
    return float(np.real(out))


def continue_cycles(problem: CycleProblem, u0: np.ndarray, direction: float | np.ndarray = 1.0,
                    lower: float = -np.inf, upper: float = np.inf, start: str = "",
                    state_scale: np.ndarray | None = None, progress: bool | str = False,
                    hopf_value: float | None = None) -> CycleBranch:
    """Continue the cycle u0 in the free parameter within [lower, upper] (SI).

    ``direction``: +1/-1 for the parameter to grow/shrink first, or a full direction vector
    in u. ``state_scale`` [state units]: per-state sizes of the arclength (default: the
    start cycle's amplitudes, floored at 1e-3 of their maximum ratio to the psi scale).
    """
    import time

    t0 = time.perf_counter()
    sysm = problem.system
    problem.set_reference(u0)
    if state_scale is None:
        amp = problem.amplitudes(u0)
        state_scale = np.maximum(amp, 1e-2 * amp.max() + 1e-15)
    scale = problem.scale(u0, np.asarray(state_scale, dtype=float))
    if np.isscalar(direction):
        dvec = np.zeros(sysm.size)
        dvec[-1] = float(direction)
    else:
        dvec = np.asarray(direction, dtype=float)
    lo = np.full(sysm.size, -np.inf)
    hi = np.full(sysm.size, np.inf)
    lo[-1], hi[-1] = lower, upper
    lo[sysm.n_x] = 0.0  # a period must stay positive
    tol = problem.settings.multiplier_tol
    monitors = {"PD": lambda u: _pd_monitor(problem.multipliers(u)),
                "NS": lambda u: _ns_monitor(problem.multipliers(u))}
    end_amp = 0.5 * problem.settings.hopf_amplitude

    last = {"u": u0}
    sizes = [problem.size(u0)]

    def at_hopf(u):
        """The branch shrank onto an equilibrium: it ends at a Hopf point. Passing through
        one flips the cycle's deviation from its mean (eps -> -eps of the Hopf eigenvector
        orbit), which the phase condition keeps aligned otherwise; a step can also touch it
        and come back on the same cycles (a sharp minimum of the size)."""
        flipped = problem.correlation(u, last["u"]) < 0
        last["u"] = u
        sizes.append(problem.size(u))
        if flipped:
            return HOPF_FLIP
        if sizes[-1] < end_amp:
            return HOPF_SMALL
        if len(sizes) >= 3 and sizes[-3] > sizes[-2] < sizes[-1] and sizes[-2] < 0.05 * max(sizes):
            return HOPF_BOUNCE
        return None

    br = cont.continue_branch(problem.residual, problem.jacobian, u0, direction=dvec,
                              settings=problem.settings.continuation(), scale=scale, lower=lo,
                              upper=hi, monitors=monitors, progress=progress,
                              on_point=problem.set_reference, stop=at_hopf)
    if br.status == "stopped" and br.message in (HOPF_FLIP, HOPF_BOUNCE):
        br = _drop_last(br)  # the point past (or back from) the Hopf point
    while len(br.points) > 1 and problem.size(br.points[-1]) < 0.1 * end_amp:
        # a corrector (or the landing on a bound) converged onto the equilibrium: no cycle
        br = _drop_last(br)
        if br.status != "stopped" or br.message not in HOPF_ENDS:
            br.status, br.message = "stopped", HOPF_SMALL
    pts = br.points
    mus = []
    for u in pts:
        problem.set_reference(u)
        mus.append(problem.multipliers(u))
    mus = np.array(mus)
    special: list[SpecialPoint] = []
    if hopf_value is not None:
        special.append(SpecialPoint("hopf", 0, float(hopf_value), problem.period(pts[0]),
                                    [0.0] * problem.n, [], True))
    located = _locate_special(problem, br, mus)
    peak = max(problem.size(u) for u in pts)
    touch = [sp for sp in located if sp.kind == "LPC" and sp.u is not None
             and problem.size(sp.u) < 0.05 * peak]
    if touch:  # the branch touched a Hopf point within one step and came back: end there
        br = _truncate(br, touch[0].index + 1)
        br.status, br.message = "stopped", HOPF_BOUNCE
        pts, mus = br.points, mus[: touch[0].index + 1]
        located = [sp for sp in _locate_special(problem, br, mus) if sp.index < len(pts) - 1]
    special += located
    status = br.status
    if status == "stopped" and br.message in HOPF_ENDS:
        status = "hopf"
        special.append(_end_hopf(problem, pts[-1], len(pts) - 1))
    special.sort(key=lambda s: (s.index, s.kind))
    return CycleBranch(
        model=getattr(problem.model, "name", "f"), model_hash=getattr(problem.model, "hash", ""),
        free=problem.free, state_names=problem.state_names,
        parameter=pts[:, -1].copy(), period=pts[:, sysm.n_x].copy(),
        amplitudes=np.array([problem.amplitudes(u) for u in pts]), multipliers=mus,
        n_unstable=np.array([_n_unstable(m, tol) for m in mus]),
        iterations=np.array(br.newton_iterations), trivial_error=np.abs(mus[:, 0] - 1.0),
        profiles=np.array([sysm.states(u).reshape(-1, problem.n) for u in pts]),
        mesh=sysm.mesh.copy(), ncol=sysm.ncol, status=status, message=br.message,
        start=start, params=dict(zip(getattr(problem.model, "param_names", []),
                                     map(float, problem.p), strict=False)),
        special=special, elapsed=time.perf_counter() - t0)


def _locate_special(problem: CycleProblem, br: cont.Branch, mus: np.ndarray) -> list[SpecialPoint]:
    """LPC (parameter component of the tangent changes sign), PD and NS (monitors)."""
    out = []
    tq = br.tangents[:, -1]
    sizes = np.array([problem.size(u) for u in br.points])
    # a turn of the parameter at a branch end where the cycle has shrunk to < 5 % of its
    # largest size is the Hopf point the branch ends at, not a fold of cycles
    events = [cont.Event("LPC", int(i)) for i in np.flatnonzero(np.sign(tq[:-1]) * np.sign(tq[1:]) < 0)
              if not (i >= len(sizes) - 3 and min(sizes[i], sizes[i + 1]) < 0.05 * sizes.max())]
    for e in br.events:
        if e.name == "NS" and not _complex_pair_near_circle(mus[e.index], mus[e.index + 1]):
            continue  # a neutral saddle (real mu_i mu_j = 1), not a torus bifurcation
        events.append(e)
    for e in events:
        problem.set_reference(br.points[e.index])
        if e.name == "LPC":
            t_i = br.tangents[e.index]
            s = br.scale

            def monitor(u, t_i=t_i, s=s):
                J = cont._scale_columns(problem.jacobian(u), s)
                return float(cont.null_tangent(J, t_i)[-1])
        else:
            fun = _pd_monitor if e.name == "PD" else _ns_monitor

            def monitor(u, fun=fun):
                return fun(problem.multipliers(u))
        res = cont.locate_event(problem.residual, problem.jacobian, br, e, monitor)
        u = res.u if res.converged else br.points[e.index]
        out.append(SpecialPoint(e.name, e.index, problem.parameter(u), problem.period(u),
                                list(map(float, problem.amplitudes(u))),
                                list(problem.multipliers(u)), bool(res.converged), np.array(u)))
    return out


def _truncate(br: cont.Branch, m: int) -> cont.Branch:
    """The first m points of a branch (events inside them kept)."""
    return cont.Branch(br.points[:m], br.tangents[:m], br.arclength[:m], br.status,
                       br.message, br.newton_iterations[:m],
                       {k: v[:m] for k, v in br.monitors.items()},
                       [e for e in br.events if e.index + 1 < m], br.scale)


def _drop_last(br: cont.Branch) -> cont.Branch:
    return _truncate(br, len(br.points) - 1)


def _end_hopf(problem: CycleProblem, u: np.ndarray, index: int) -> SpecialPoint:
    """The Hopf point where a branch ended (small cycle u): refined by Newton on the Hopf
    system if that lands within 2 % of the end parameter, else the end value (unlocated)."""
    value, located = problem.parameter(u), False
    try:
        hopf = nearest_hopf(problem.model, _with(problem.p, problem.i_free, value), problem.free)
        if abs(hopf.p[problem.i_free] - value) <= 0.02 * max(abs(value), 1e-12):
            value, located = float(hopf.p[problem.i_free]), True
    except CycleError:
        pass
    return SpecialPoint("hopf", index, float(value), problem.period(u),
                        [0.0] * problem.n, [], located)


def _complex_pair_near_circle(mu_a: np.ndarray, mu_b: np.ndarray) -> bool:
    both = np.concatenate([mu_a[1:], mu_b[1:]])
    near = both[np.abs(np.abs(both) - 1) < 0.5]
    return bool(np.any(np.abs(near.imag) > 1e-6))


def cycle_branch(model, p, free: str, start: str = "simulation", hopf_value: float | None = None,
                 lower: float = -np.inf, upper: float = np.inf, direction: float = 1.0,
                 settings: CycleSettings | None = None, t_end: float = 30.0,
                 progress: bool | str = False, hopf_omega: float | None = None) -> CycleBranch:
    """A cycle branch of ``model`` at parameters ``p`` [np] in parameter ``free``.

    ``start="simulation"``: from the settled run at p (``t_end`` [s]); ``start="hopf"``: from
    the Hopf point refined from ``free`` = ``hopf_value`` (default p[free]) and the pair of
    frequency ``hopf_omega`` [rad/s] (default: see :func:`.hopf.default_pair`); continued in
    ``direction`` (simulation start) within [lower, upper].
    """
    problem = CycleProblem(model, p, free, settings)
    if start == "simulation":
        u0, _ = start_from_simulation(problem, t_end=t_end)
        return continue_cycles(problem, u0, direction, lower, upper,
                               start=f"simulation at {free} = {problem.p[problem.i_free]:.6g}",
                               progress=progress)
    if start != "hopf":
        raise ValueError(f"start = {start!r} must be 'simulation' or 'hopf'")
    q0 = _with(problem.p, problem.i_free, problem.p[problem.i_free] if hopf_value is None
               else hopf_value)
    hopf = nearest_hopf(model, q0, free, hopf_omega)
    u0 = start_at_hopf(problem, hopf)
    # continue away from the Hopf point: the amplitude must grow
    value = float(hopf.p[problem.i_free])
    eq = np.broadcast_to(hopf.x, problem.system.states(u0).shape)
    dvec = u0 - problem.system.pack(eq, problem.period(u0), value)
    # arclength unit ~ a 0.1 rad cycle; states the eigenvector hardly moves (e.g. eta of a
    # lateral mode, excited at second order) get at least 1 % of that, else their small
    # nonlinear motion would dominate the arclength and stall the branch
    scale = np.abs(hopf.q) / np.abs(hopf.q[problem.rotations]).max()
    scale = 0.1 * np.maximum(scale, 1e-2)
    branch = continue_cycles(problem, u0, dvec, lower, upper,
                             start=f"Hopf point at {free} = {value:.10g} ({hopf.mode}, "
                                   f"{hopf.criticality}, l1 = {hopf.l1:.4g})",
                             progress=progress, state_scale=scale, hopf_value=value)
    return branch


def point_u(branch: CycleBranch, i: int) -> np.ndarray:
    """The unknown vector u = [nodes, T, q] of branch point i (for a problem on its mesh)."""
    return np.concatenate([branch.profiles[i].ravel(), [branch.period[i], branch.parameter[i]]])


def cycle_at(problem: CycleProblem, branch: CycleBranch, value: float,
             stable_only: bool = False) -> np.ndarray:
    """The branch's cycle at ``free`` = ``value`` exactly: Newton at fixed parameter from the
    nearest branch point (the nearest stable one with ``stable_only``). ``problem`` must be
    on the branch's mesh (``CycleProblem(..., mesh=branch.mesh)``)."""
    cand = np.flatnonzero(branch.stable) if stable_only else np.arange(len(branch))
    if cand.size == 0:
        raise CycleError("the branch has no stable cycle")
    i = int(cand[np.argmin(np.abs(branch.parameter[cand] - value))])
    u0 = point_u(branch, i)
    u0[-1] = value
    problem.set_reference(u0)
    p = _with(problem.p, problem.i_free, value)
    try:
        u, _, _ = newton(problem.system, u0, p, problem.ref, tol=problem.settings.start_tol,
                         max_iter=20)
    except CollocationError as exc:
        raise CycleError(f"no cycle at {problem.free} = {value:g} next to branch point {i}: "
                         f"{exc}") from None
    problem.set_reference(u)
    return u


def _with(p: np.ndarray, i: int, value: float) -> np.ndarray:
    q = np.array(p, dtype=float)
    q[i] = value
    return q


def nearest_hopf(model, p: np.ndarray, free: str, omega: float | None = None):
    """The Hopf point of ``free`` next to p (:func:`.hopf.refine_hopf`: Newton on the
    extended system from the pair with frequency nearest ``omega`` [rad/s], default
    :func:`.hopf.default_pair`, the shimmy pair nearest to the imaginary axis at p)."""
    from .hopf import HopfError, refine_hopf

    try:
        return refine_hopf(model, p, free, eigenvalue=None if omega is None else complex(0.0, omega))
    except (HopfError, np.linalg.LinAlgError, RuntimeError) as exc:
        raise CycleError(f"no Hopf point of {free} near {free} = "
                         f"{p[model.param_names.index(free)]:.6g}: {exc}") from None
