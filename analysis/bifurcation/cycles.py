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
from dataclasses import dataclass, replace

import numpy as np

from . import continuation as cont
from .collocation import (
    DEFAULT_NCOL,
    DEFAULT_NTST,
    CollocationSystem,
    floquet_multipliers,
    make_system,
)
from .cycle_result import CycleBranch, SpecialPoint

HOPF_FLIP = "passed through a Hopf point (the cycle shrank to the equilibrium)"
HOPF_SMALL = "reached a Hopf point (cycle amplitude below hopf_amplitude / 2)"
HOPF_BOUNCE = "touched a Hopf point (the cycle shrank to < 5 % of its largest size and grew again)"
HOPF_ENDS = (HOPF_FLIP, HOPF_SMALL, HOPF_BOUNCE)
REMESH = "the mesh error estimate exceeds mesh_tol: new mesh"
#: a cycle corrected from a run whose size (psi/delta amplitude) is below this fraction of
#: the run's has collapsed onto the equilibrium (:func:`start_from_simulation`)
COLLAPSE_RATIO = 1e-3
#: bisections of a step whose ends differ in stability with no special point between
#: (:func:`_insert_stability_changes`)
STABILITY_BISECTIONS = 4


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
    adapt: bool = True
    mesh_tol: float = 1e-4
    ntst_max: int = 320
    trivial_tol: float = 1e-4
    jump_retries: int = 1

    def __post_init__(self) -> None:
        if self.ntst < 4:
            raise ValueError(f"ntst = {self.ntst} is outside its valid range [4, inf)")
        if self.adapt and self.ntst_max < self.ntst:
            raise ValueError(f"ntst_max = {self.ntst_max} is below ntst = {self.ntst}")
        if not self.mesh_tol > 0 or not self.trivial_tol > 0:
            raise ValueError("mesh_tol and trivial_tol must be > 0")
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
        self.state_scale: np.ndarray | None = None  # per-state unit of the branch (continue_cycles)
        self._jac: dict[bytes, object] = {}       # (mesh, u, ref) -> Jacobian; the last few points
        self._mu: dict[bytes, np.ndarray] = {}    # (mesh, u) -> multipliers (no ref in them)
        self._amp: dict[bytes, np.ndarray] = {}   # (mesh, u) -> amplitudes

    def component_name(self, i: int) -> str:
        """What component i of u = [nodes, T, q] is, in words (for messages)."""
        sysm = self.system
        if i == sysm.n_x:
            return "the period T [s]"
        if i == sysm.n_x + 1:
            return f"the free parameter {self.free}"
        node, k = divmod(i, self.n)
        return f"{self.state_names[k]} at collocation node {node}"

    def use_system(self, system: CollocationSystem) -> None:
        """Work on ``system`` (the same equations on another mesh) from now on."""
        self.system = system

    def _key(self, u: np.ndarray) -> bytes:
        return self.system.mesh.tobytes() + np.asarray(u, dtype=float).tobytes()

    # --- the equations -------------------------------------------------------------------
    def residual(self, u: np.ndarray) -> np.ndarray:
        return self.system.residual(u, self.p, self.ref)

    def jacobian(self, u: np.ndarray) -> cont.StructuredJacobian:
        """The collocation Jacobian at u, with its solver by condensation
        (:meth:`.collocation.CollocationSystem.bordered_solve`)."""
        key = self._key(u) + self.ref.tobytes()
        if key not in self._jac:
            if len(self._jac) > 8:
                self._jac.clear()
            self._jac[key] = cont.StructuredJacobian(self.system.jacobian(u, self.p, self.ref),
                                                     self.system.bordered_solve)
        return self._jac[key]

    def multipliers(self, u: np.ndarray) -> np.ndarray:
        """Floquet multipliers at u, the trivial one (closest to 1) first (computed once per
        point of a branch: the monitors and the branch result share them)."""
        key = self._key(u)
        if key not in self._mu:
            if len(self._mu) > 1024:
                self._mu.clear()
            self._mu[key] = floquet_multipliers(self.system, u, self.p)
        return self._mu[key]

    def set_reference(self, u: np.ndarray) -> None:
        self.ref = np.asarray(u, dtype=float).copy()

    # --- the mesh --------------------------------------------------------------------------
    def error_scale(self, u: np.ndarray) -> np.ndarray:
        """Per-state unit [state units] of the error estimate: the cycle's amplitude, at least
        1 % of the largest amplitude measured in the branch's state scale."""
        amp = self.amplitudes(u)
        ss = self.state_scale if self.state_scale is not None else np.maximum(amp, 1e-300)
        ratio = float(np.max(amp / ss))
        return np.maximum(amp, 1e-2 * ratio * ss) + 1e-300

    def mesh_error(self, u: np.ndarray) -> float:
        """The largest estimated error of the cycle u on its mesh, in units of its amplitudes."""
        return float(np.max(self.system.error_estimate(u, self.error_scale(u))))

    def proposed_mesh(self, u: np.ndarray) -> np.ndarray | None:
        """A better mesh for u when its error estimate exceeds ``mesh_tol`` (None if not, or if
        no mesh within ``ntst_max`` does markedly better): equidistributed, with the ntst
        predicted to give mesh_tol / 4."""
        st = self.settings
        if not st.adapt:
            return None
        scale = self.error_scale(u)
        err = float(np.max(self.system.error_estimate(u, scale)))
        if err <= st.mesh_tol:
            return None
        mesh, predicted = self.system.equidistribute(u, scale, tol=st.mesh_tol / 4,
                                                     ntst_range=(st.ntst, st.ntst_max))
        if len(mesh) - 1 <= self.system.ntst and predicted > 0.5 * err:
            return None  # at ntst_max with the mesh already near equidistribution
        return mesh

    def remesh(self, u: np.ndarray, mesh: np.ndarray, direction: np.ndarray | None = None):
        """Move to ``mesh``: returns u (and ``direction``, a vector in u) on the new mesh."""
        old = self.system
        self.use_system(old.on_mesh(mesh))
        u_new = old.transfer(u, self.system)
        d_new = None if direction is None else old.transfer(direction, self.system)
        return u_new, d_new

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
        """Half peak-to-peak of every state over the cycle [state units] (cached per point:
        the Hopf-end test, the mesh check and the branch result share them)."""
        key = self._key(u)
        if key not in self._amp:
            if len(self._amp) > 1024:
                self._amp.clear()
            x = self.profile(u)[1]
            self._amp[key] = 0.5 * (x.max(axis=0) - x.min(axis=0))
        return self._amp[key]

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
def solve_cycle(problem: CycleProblem, u0: np.ndarray, p: np.ndarray | None = None,
                border: tuple[np.ndarray, float] | None = None, max_iter: int = 20):
    """Newton (:func:`.continuation.newton`) on the collocation system of ``problem`` from u0
    -> :class:`.continuation.NewtonResult` with the full u.

    Without ``border`` the parameter stays at u0[-1] (square in the nodes and T); with
    ``border = (row, target)`` it is free and ``row . u = target`` is added. The phase
    reference is ``problem.ref``; tolerance ``settings.start_tol`` on max|G|.
    """
    sysm, ref = problem.system, problem.ref
    p = problem.p if p is None else np.asarray(p, dtype=float)
    tol = problem.settings.start_tol
    if border is not None:
        return cont.newton(lambda u: sysm.residual(u, p, ref),
                           lambda u: sysm.jacobian(u, p, ref), u0, tol, max_iter, border=border)
    q = float(u0[-1])

    def full(v):
        return np.append(v, q)

    res = cont.newton(lambda v: sysm.residual(full(v), p, ref),
                      lambda v: sysm.jacobian(full(v), p, ref)[:, :-1], np.asarray(u0)[:-1],
                      tol, max_iter)
    res.u = full(res.u)
    return res


def _failure(res) -> str:
    return f"{res.message} (max|G| = {res.residual_norm:.3g})"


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
    res = solve_cycle(problem, u0, p, border=(row, target))
    if not res.converged:
        raise CycleError(f"no cycle next to the Hopf point {problem.free} = {value:.6g}: "
                         f"{_failure(res)}")
    problem.set_reference(res.u)
    return res.u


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
                          psi0: float = 0.02, x0=None, limits=None) -> tuple[np.ndarray, object]:
    """A corrected cycle (u) from a settled run at the problem's parameters, and the run.

    The run uses the shimmy protocol (``simulate``: psi(0) = ``psi0`` [rad], ``t_end`` [s])
    with the full record over its last ``window`` seconds; ``limits``: its
    :class:`~..nonlinear.simulate.StateLimits` (default: the map's).
    """
    from ..nonlinear.simulate import SimulationOptions, StateLimits, simulate

    opts = SimulationOptions(t_end=t_end, window=window, psi0=psi0, reltol=1e-9, abstol=1e-11,
                             sample_rate=2000.0, limits=limits or StateLimits())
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
    res = solve_cycle(problem, u0)
    if not res.converged:
        raise CycleError(f"the simulated cycle did not converge on the mesh: {_failure(res)}")
    # a slowly decaying oscillation corrects onto the equilibrium (a constant "cycle"):
    # no cycle there, and continuing it would only refine the mesh on nothing
    run_amp = max(0.5 * float(np.ptp(x[i])) for i in problem.rotations)
    if problem.size(res.u) < COLLAPSE_RATIO * run_amp:
        raise CycleError(f"the simulated oscillation (amplitude {run_amp:.3g} rad) corrected onto "
                         f"the equilibrium (cycle amplitude {problem.size(res.u):.3g} rad): no "
                         "cycle there")
    problem.set_reference(res.u)
    return res.u, run


# --- continuation ------------------------------------------------------------------------
def _stability(mu: np.ndarray, tol: float) -> tuple[int, bool]:
    """(multipliers certainly outside the unit circle, stability uncertain).

    The margin is the accuracy the discretization supports, max(tol, 10 |mu_1 - 1|): a
    multiplier beyond 1 + margin is unstable; one in (1 + tol, 1 + margin] cannot be told
    from the unit circle and, without a certain one, makes the label uncertain.
    """
    margin = max(tol, 10 * abs(mu[0] - 1.0))
    a = np.abs(mu[1:])
    n = int(np.sum(a > 1 + margin))
    return n, n == 0 and bool(np.any(a > 1 + tol))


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

    With ``settings.adapt`` the branch is continued in pieces: a point whose error estimate
    exceeds ``mesh_tol`` ends a piece, the mesh is equidistributed (ntst changed if the
    estimate asks for it) and the next piece starts from that cycle and its tangent moved
    onto the new mesh. Every point keeps its own mesh.
    """
    import time

    t0 = time.perf_counter()
    problem.set_reference(u0)
    if state_scale is None:
        amp = problem.amplitudes(u0)
        state_scale = np.maximum(amp, 1e-2 * amp.max() + 1e-15)
    state_scale = np.asarray(state_scale, dtype=float)
    problem.state_scale = state_scale
    if np.isscalar(direction):
        dvec = np.zeros(problem.system.size)
        dvec[-1] = float(direction)
    else:
        dvec = np.asarray(direction, dtype=float)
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

    def size_at(u, sysm):
        problem.use_system(sysm)
        return problem.size(u)

    pieces = _continue_pieces(problem, u0, dvec, lower, upper, at_hopf, last, progress)
    notes: list[str] = []
    h_max = problem.settings.h_max
    for _ in range(problem.settings.jump_retries):
        pts, syss, tans, owners = _flat(pieces)
        jump = _find_jump(problem, pts, syss, tans, u0, state_scale)
        if jump is None:
            break
        # continue again from the last good point with a quarter of the step
        m, why = jump
        k, i = owners[m - 1]
        sysm, b = pieces[k]
        pieces = pieces[:k] + [(sysm, _truncate(b, i + 1))]
        h_max *= 0.25
        notes.append(f"{why.split(';')[0]}; continued from the point before it with h_max = "
                     f"{h_max:g}")
        problem.use_system(sysm)
        last["u"] = b.points[i]
        sizes[:] = [size_at(u, sy) for u, sy in zip(pts[:m], syss[:m], strict=True)]
        pieces += _continue_pieces(problem, b.points[i], b.tangents[i] * b.scale, lower, upper,
                                   at_hopf, last, progress, h_max=h_max,
                                   steps=problem.settings.max_steps - (m - 1), adapt_start=False)
    systems, br = pieces[-1]
    if br.status == "stopped" and br.message in (HOPF_FLIP, HOPF_BOUNCE):
        br = _drop_last(br)  # the point past (or back from) the Hopf point
    problem.use_system(systems)
    while len(br.points) > 1 and problem.size(br.points[-1]) < 0.1 * end_amp:
        # a corrector (or the landing on a bound) converged onto the equilibrium: no cycle
        br = _drop_last(br)
        if br.status != "stopped" or br.message not in HOPF_ENDS:
            br.status, br.message = "stopped", HOPF_SMALL
    pieces[-1] = (systems, br)
    status, message = br.status, br.message
    # the points of all pieces (a piece's last point is the next one's first, on a new mesh)
    pts, syss, tans, iters, mus, located = [], [], [], [], [], []
    for k, (sysm, b) in enumerate(pieces):
        problem.use_system(sysm)
        keep = len(b.points) - (1 if k < len(pieces) - 1 else 0)
        m_k = []
        for u in b.points:
            problem.set_reference(u)
            m_k.append(problem.multipliers(u))
        m_k = np.array(m_k)
        for sp in _locate_special(problem, b, m_k, final=k == len(pieces) - 1):
            sp.index += len(pts)
            sp.mesh = sysm.mesh.copy()
            located.append(sp)
        pts += list(b.points[:keep])
        syss += [sysm] * keep
        tans += list(b.tangents[:keep])
        iters += list(b.newton_iterations[:keep])
        mus += list(m_k[:keep])

    peak = max(size_at(u, sy) for u, sy in zip(pts, syss, strict=True))
    touch = [sp for sp in located if sp.kind == "LPC" and sp.u is not None
             and size_at(sp.u, problem.system.on_mesh(sp.mesh)) < 0.05 * peak]
    m = len(pts)
    if touch:  # the branch touched a Hopf point within one step and came back: end there
        m = touch[0].index + 1
        status, message = "stopped", HOPF_BOUNCE
    jump = _find_jump(problem, pts[:m], syss[:m], tans[:m], u0, state_scale)
    if jump is not None:
        m, message = jump
        status = "jumped"
    pts, syss, mus, iters = pts[:m], syss[:m], list(mus[:m]), iters[:m]
    located = [sp for sp in located if sp.index < m - 1]
    _insert_stability_changes(problem, pts, syss, mus, iters, located)
    mus = np.array(mus)
    special: list[SpecialPoint] = []
    if hopf_value is not None:
        special.append(SpecialPoint("hopf", 0, float(hopf_value), float(pts[0][-2]),
                                    [0.0] * problem.n, [], True))
    special += located
    problem.use_system(syss[-1])
    if status == "stopped" and message in HOPF_ENDS:
        status = "hopf"
        special.append(_end_hopf(problem, pts[-1], len(pts) - 1))
    special.sort(key=lambda s: (s.index, s.kind))
    amps, errs, profiles, meshes = [], [], [], []
    for u, sysm in zip(pts, syss, strict=True):
        problem.use_system(sysm)
        amps.append(problem.amplitudes(u))
        errs.append(problem.mesh_error(u))
        profiles.append(sysm.states(u).reshape(-1, problem.n))
        meshes.append(sysm.mesh)
    tol = problem.settings.multiplier_tol
    stab = [_stability(mu, tol) for mu in mus]
    return CycleBranch(
        model=getattr(problem.model, "name", "f"), model_hash=getattr(problem.model, "hash", ""),
        free=problem.free, state_names=problem.state_names,
        parameter=np.array([u[-1] for u in pts]), period=np.array([u[-2] for u in pts]),
        amplitudes=np.array(amps), multipliers=mus,
        n_unstable=np.array([n for n, _ in stab]), iterations=np.array(iters),
        trivial_error=np.abs(mus[:, 0] - 1.0), profiles=_padded(profiles),
        mesh=_padded(meshes), ncol=problem.system.ncol, status=status, message=message,
        start=start, params=dict(zip(getattr(problem.model, "param_names", []),
                                     map(float, problem.p), strict=False)),
        special=special, elapsed=time.perf_counter() - t0,
        uncertain=np.array([c for _, c in stab], dtype=bool), mesh_error=np.array(errs),
        mesh_tol=problem.settings.mesh_tol, trivial_tol=problem.settings.trivial_tol,
        notes=notes)


def _insert_stability_changes(problem: CycleProblem, pts: list, syss: list, mus: list,
                              iters: list, located: list[SpecialPoint]) -> None:
    """Where a step's two cycles differ in stability (a multiplier certainly outside the
    unit circle at one end only, neither end uncertain) and no LPC, PD or NS is located
    between them (e.g. a real multiplier through +1 at a branch point of cycles), bisect
    the step (:data:`STABILITY_BISECTIONS` times, cycles corrected at fixed parameter) and insert the
    last cycle of the first end's stability: the branch then holds its stable cycles to
    within 1/2^k of the step. Lists are changed in place, ``located`` indices shifted."""
    tol = problem.settings.multiplier_tol
    explained = {sp.index for sp in located if sp.kind in ("LPC", "PD", "NS")}
    for i in range(len(pts) - 2, -1, -1):  # from the end: inserting keeps earlier indices
        (n_a, unc_a), (n_b, unc_b) = _stability(mus[i], tol), _stability(mus[i + 1], tol)
        st_a = n_a == 0
        if (unc_a or unc_b or st_a == (n_b == 0) or i in explained
                or syss[i] is not syss[i + 1]):
            continue
        problem.use_system(syss[i])
        lo, hi, keep = 0.0, 1.0, None
        for _ in range(STABILITY_BISECTIONS):
            t = 0.5 * (lo + hi)
            problem.set_reference(pts[i] if keep is None else keep[0])
            res = solve_cycle(problem, (1 - t) * pts[i] + t * pts[i + 1])
            if not res.converged:
                break
            problem.set_reference(res.u)
            mu = problem.multipliers(res.u)
            n, uncertain = _stability(mu, tol)
            if not uncertain and (n == 0) == st_a:
                lo, keep = t, (res.u, mu, res.iterations)
            else:  # the other stability, or one the multipliers cannot tell: not kept
                hi = t
        if keep is None:
            continue
        pts.insert(i + 1, keep[0])
        syss.insert(i + 1, syss[i])
        mus.insert(i + 1, keep[1])
        iters.insert(i + 1, keep[2])
        for sp in located:
            if sp.index > i:
                sp.index += 1


def _flat(pieces: list) -> tuple[list, list, list, list]:
    """(points, their systems, tangents, (piece, index in it)) of a branch's pieces, a
    piece's last point left out where the next piece starts from it."""
    pts, syss, tans, owners = [], [], [], []
    for k, (sysm, b) in enumerate(pieces):
        keep = len(b.points) - (1 if k < len(pieces) - 1 else 0)
        pts += list(b.points[:keep])
        syss += [sysm] * keep
        tans += list(b.tangents[:keep])
        owners += [(k, i) for i in range(keep)]
    return pts, syss, tans, owners


def _padded(arrays: list[np.ndarray]) -> np.ndarray:
    """Arrays of different first lengths stacked, NaN-padded at the end [m, max len, ...]."""
    longest = max(len(a) for a in arrays)
    out = np.full((len(arrays), longest, *arrays[0].shape[1:]), np.nan)
    for i, a in enumerate(arrays):
        out[i, :len(a)] = a
    return out


def _continue_pieces(problem: CycleProblem, u0: np.ndarray, dvec: np.ndarray, lower: float,
                     upper: float, at_hopf, last: dict, progress, h_max: float | None = None,
                     steps: int | None = None, adapt_start: bool = True) -> list:
    """[(system, continuation.Branch)] of the pieces of an adaptive branch (one if no point
    needed a new mesh); ``h_max``, ``steps``: instead of the settings'."""
    st = problem.settings
    proposal: dict = {}

    def stop(u):
        reason = at_hopf(u)
        if reason:
            return reason
        mesh = problem.proposed_mesh(u)
        if mesh is not None:
            proposal["mesh"] = mesh
            return REMESH
        return None

    pieces = []
    h_max = st.h_max if h_max is None else h_max
    u, d, h = u0, dvec, min(st.h0, h_max)
    steps = st.max_steps if steps is None else steps
    for _ in range(4 if adapt_start else 0):  # the start cycle on an adapted mesh
        mesh = problem.proposed_mesh(u)
        if mesh is None:
            break
        u, d = problem.remesh(u, mesh, d)
        problem.set_reference(u)
        res = solve_cycle(problem, u)
        if not res.converged:
            break  # the continuation's start correction tries again (or reports it)
        u = res.u
    last["u"] = u
    monitors = {"PD": lambda v: _pd_monitor(problem.multipliers(v)),
                "NS": lambda v: _ns_monitor(problem.multipliers(v))}
    while True:
        sysm = problem.system
        lo = np.full(sysm.size, -np.inf)
        hi = np.full(sysm.size, np.inf)
        lo[-1], hi[-1] = lower, upper
        lo[sysm.n_x] = 0.0  # a period must stay positive
        cs = replace(st.continuation(), max_steps=steps, h_max=h_max,
                     h0=min(max(h, st.h_min), h_max))
        problem.set_reference(u)
        br = cont.continue_branch(problem.residual, problem.jacobian, u, direction=d,
                                  settings=cs, scale=problem.scale(u, problem.state_scale),
                                  lower=lo, upper=hi, monitors=monitors, progress=progress,
                                  on_point=problem.set_reference, stop=stop,
                                  names=problem.component_name)
        pieces.append((sysm, br))
        steps -= len(br) - 1
        if not (br.status == "stopped" and br.message == REMESH):
            return pieces
        if steps <= 0:
            br.status, br.message = "max_steps", ""
            return pieces
        u, d = problem.remesh(br.points[-1], proposal["mesh"], br.tangents[-1] * br.scale)
        last["u"] = u
        h = br.h


def _locate_special(problem: CycleProblem, br: cont.Branch, mus: np.ndarray,
                    final: bool = True) -> list[SpecialPoint]:
    """LPC (parameter component of the tangent changes sign), PD and NS (monitors) on one
    piece of a branch (``final``: the piece the branch ends with)."""
    out = []
    tq = br.tangents[:, -1]
    sizes = np.array([problem.size(u) for u in br.points])
    # a turn of the parameter at a branch end where the cycle has shrunk to < 5 % of its
    # largest size is the Hopf point the branch ends at, not a fold of cycles
    events = [cont.Event("LPC", int(i)) for i in np.flatnonzero(np.sign(tq[:-1]) * np.sign(tq[1:]) < 0)
              if not (final and i >= len(sizes) - 3
                      and min(sizes[i], sizes[i + 1]) < 0.05 * sizes.max())]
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


def _find_jump(problem: CycleProblem, pts: list, syss: list, tans: list, u0: np.ndarray,
               state_scale: np.ndarray) -> tuple[int, str] | None:
    """(points to keep, reason) if a step of the branch jumped, else None.

    A jump is a step that (a) lands on cycles the branch has already visited: the cycle's
    signature (parameter, period, state amplitudes in the continuation's units) lies within
    a quarter of the step from the polyline of the points before the last two; or (b)
    crosses a fold undetected: the parameter moves against the tangent at both ends.
    """
    if len(pts) < 3:
        return None
    ps = problem.settings.param_scale or max(abs(float(u0[-1])), 1.0)
    T0 = float(u0[-2])
    Z = []
    for u, sysm in zip(pts, syss, strict=True):
        problem.use_system(sysm)
        Z.append(np.concatenate([[u[-1] / ps, u[-2] / T0], problem.amplitudes(u) / state_scale]))
    Z = np.array(Z)
    q = np.array([u[-1] for u in pts])
    free = problem.free
    for k in range(1, len(Z)):
        step = float(np.linalg.norm(Z[k] - Z[k - 1]))
        dq = q[k] - q[k - 1]
        ta, tb = np.sign(tans[k - 1][-1]), np.sign(tans[k][-1])
        if abs(dq) > 1e-9 * ps and ta == tb != 0 and np.sign(dq) != ta:
            return k, (f"jumped: the step from {free} = {q[k - 1]:.8g} to {q[k]:.8g} moved the "
                       "parameter against the branch's direction at both ends (a fold crossed "
                       "undetected); the branch is cut before it (lower --h-max)")
        if k >= 4:
            A, B = Z[:k - 3], Z[1:k - 2]
            AB = B - A
            t = np.clip(np.einsum("ij,ij->i", Z[k] - A, AB) / np.maximum(
                np.einsum("ij,ij->i", AB, AB), 1e-300), 0.0, 1.0)
            d = np.linalg.norm(Z[k] - A - t[:, None] * AB, axis=1)
            j = int(np.argmin(d))
            if d[j] < 0.25 * step:
                return k, (f"jumped: the step from {free} = {q[k - 1]:.8g} to {q[k]:.8g} landed on "
                           f"cycles already visited (near point {j}, {free} = {q[j]:.8g}); the "
                           "branch is cut before it (lower --h-max)")
    return None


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
    """The unknown vector u = [nodes, T, q] of branch point i (on its mesh,
    ``branch.mesh_of(i)``)."""
    prof = branch.profiles[i]
    prof = prof[~np.isnan(prof).any(axis=1)]
    return np.concatenate([prof.ravel(), [branch.period[i], branch.parameter[i]]])


def cycle_at(problem: CycleProblem, branch: CycleBranch, value: float,
             stable_only: bool = False) -> np.ndarray:
    """The branch's cycle at ``free`` = ``value`` exactly: Newton at fixed parameter from the
    nearest branch point (the nearest stable one with ``stable_only``), on that point's
    mesh (``problem`` is moved onto it)."""
    cand = np.flatnonzero(branch.stable) if stable_only else np.arange(len(branch))
    if cand.size == 0:
        raise CycleError("the branch has no stable cycle")
    i = int(cand[np.argmin(np.abs(branch.parameter[cand] - value))])
    mesh = branch.mesh_of(i)
    if len(mesh) != len(problem.system.mesh) or np.any(mesh != problem.system.mesh):
        problem.use_system(problem.system.on_mesh(mesh))
    u0 = point_u(branch, i)
    u0[-1] = value
    problem.set_reference(u0)
    res = solve_cycle(problem, u0, _with(problem.p, problem.i_free, value))
    if not res.converged:
        raise CycleError(f"no cycle at {problem.free} = {value:g} next to branch point {i}: "
                         f"{_failure(res)}")
    problem.set_reference(res.u)
    return res.u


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
