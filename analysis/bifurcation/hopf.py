"""Hopf points of the straight-rolling equilibrium and their first Lyapunov coefficient.

A Hopf point is located by Newton on the extended system in u = (x, q_r, q_i, omega, alpha),
with q = q_r + i q_i and one free parameter alpha (``free``)::

    f(x, p(alpha)) = 0                 equilibrium                      [n]
    J q_r + omega q_i = 0              J q = i omega q, real part       [n]
    J q_i - omega q_r = 0              imaginary part                   [n]
    Re(c^H q) = 1,  Im(c^H q) = 0      normalization and phase (c fixed) [2]

with J = f_x(x, p). Its Jacobian is exact: d(J v)/dx = ``jac_x_dir(x, p, v)``, d(J v)/d
alpha = ``jac_xp[..., alpha] v``. Rows are scaled by the norms of the Jacobian rows at the
start point, so the Newton tolerance is relative.

First Lyapunov coefficient (Kuznetsov, Elements of Applied Bifurcation Theory, 3rd ed.,
eq. 10.52), with A q = i omega q, A^T p = -i omega p, <q, q> = <p, q> = 1, <u, v> = u^H v
and the multilinear derivatives B, C of f (generated ``f_b``, ``f_c``)::

    l1 = 1/(2 omega) Re( <p, C(q, q, conj q)> - 2 <p, B(q, A^-1 B(q, conj q))>
                         + <p, B(conj q, (2 i omega I - A)^-1 B(q, q))> )

l1 < 0: supercritical (soft onset: a small stable cycle grows as sqrt of the distance
past the point); l1 > 0: subcritical (hard onset: an unstable cycle surrounds the stable
equilibrium before the point, and the state jumps to a large cycle after it). Near the
point, x(t) - x* ~ 2 Re(z q) with dz/dt = (mu + i omega) z + c1 |z|^2 z, Re c1 = omega l1,
mu = Re(lambda); so the cycle has |z|^2 = -mu / (omega l1). l1 depends on the units of the
states (the normalization <q, q> = 1 is Euclidean in state units); its sign does not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..linear.boundary import parameter_index
from ..linear.eigen import mode_inertias, mode_label, sorted_eig
from ..linear.equilibrium import solve_equilibrium
from .continuation import NewtonResult, newton

#: relative size of l1 (against the magnitude of its terms) below which it counts as zero
L1_ZERO_RTOL = 1e-9
SUPERCRITICAL, SUBCRITICAL, DEGENERATE = "supercritical", "subcritical", "degenerate"


class HopfError(RuntimeError):
    """No Hopf point could be located (bad start, no complex pair, no convergence)."""


@dataclass(frozen=True)
class Lyapunov:
    """l1 with its eigenvectors: q (right, <q, q> = 1) and p (left, <p, q> = 1)."""

    l1: float
    q: np.ndarray
    p: np.ndarray
    terms_scale: float  # magnitude of the three terms / (2 omega): l1 is zero below ~1e-9 of it

    @property
    def criticality(self) -> str:
        return classify(self.l1, self.terms_scale)


def classify(l1: float, terms_scale: float) -> str:
    """supercritical (l1 < 0), subcritical (l1 > 0) or degenerate (l1 = 0 to round-off)."""
    if not np.isfinite(l1):
        return DEGENERATE
    if abs(l1) <= L1_ZERO_RTOL * terms_scale or terms_scale == 0.0:
        return DEGENERATE
    return SUPERCRITICAL if l1 < 0 else SUBCRITICAL


def _null_vector(M: np.ndarray) -> np.ndarray:
    """Unit right null vector of a (nearly) singular complex square matrix."""
    return np.conj(np.linalg.svd(M)[2][-1])


def lyapunov_coefficient(model, x: Sequence[float], p: Sequence[float], omega: float,
                         q: Sequence[complex] | None = None) -> Lyapunov:
    """First Lyapunov coefficient at a Hopf point (x, p) with frequency ``omega`` [rad/s].

    ``q`` (optional) is a right eigenvector guess; it is re-normalized to <q, q> = 1.
    """
    x, p = np.asarray(x, dtype=float), np.asarray(p, dtype=float)
    A = model.jac_x(x, p)
    n = len(x)
    eye = np.eye(n)
    if q is None:
        q = _null_vector(A - 1j * omega * eye)
    q = np.asarray(q, dtype=complex)
    q = q / np.linalg.norm(q)
    pv = _null_vector(A.T + 1j * omega * eye)
    pv = pv / np.conj(np.vdot(pv, q))  # <p, q> = 1
    qb = np.conj(q)
    B = model.bilinear
    c_term = np.vdot(pv, model.trilinear(x, p, q, q, qb))
    h11 = np.linalg.solve(A, B(x, p, q, qb))
    h20 = np.linalg.solve(2j * omega * eye - A, B(x, p, q, q))
    b1 = np.vdot(pv, B(x, p, q, h11))
    b2 = np.vdot(pv, B(x, p, qb, h20))
    l1 = float(np.real(c_term - 2 * b1 + b2) / (2 * omega))
    scale = float((abs(c_term) + 2 * abs(b1) + abs(b2)) / (2 * omega))
    return Lyapunov(l1, q, pv, scale)


@dataclass
class HopfPoint:
    """A located Hopf point (SI units); ``p`` is the full parameter vector."""

    model: str
    free: str  # the parameter solved for
    param_names: tuple[str, ...]
    p: np.ndarray
    x: np.ndarray  # equilibrium [state units]
    omega: float  # rad/s
    l1: float
    criticality: str
    mode: str  # DoF of the critical eigenvector (eigen.mode_label)
    q: np.ndarray = field(repr=False)  # right eigenvector, <q, q> = 1
    p_left: np.ndarray = field(repr=False)  # left eigenvector, <p, q> = 1
    residual: float = 0.0
    iterations: int = 0

    @property
    def frequency_hz(self) -> float:
        return self.omega / (2 * np.pi)

    def value(self, name: str) -> float:
        return float(self.p[self.param_names.index(name)])

    def row(self, along: str | None = None) -> dict:
        row = {} if along is None else {along: self.value(along)}
        row.update({self.free: self.value(self.free), "frequency_Hz": self.frequency_hz,
                    "omega_rad_s": self.omega, "l1": self.l1, "criticality": self.criticality,
                    "mode": self.mode})
        return row


class HopfSystem:
    """The extended system's residual and exact Jacobian in u = (x, q_r, q_i, omega, alphas).

    ``free`` names 1 (a Hopf point: square system) or 2 parameters (a Hopf curve: one
    more unknown than equations). ``c`` is the fixed normalization vector.
    """

    def __init__(self, model, p: Sequence[float], free: Sequence[str], c: np.ndarray):
        self.model = model
        self.base = np.array(p, dtype=float)
        self.free = list(free)
        self.idx = [parameter_index(model, f, "free") for f in self.free]
        self.n = model.n_states
        self.c = np.asarray(c, dtype=complex)
        self.row_scale = np.ones(3 * self.n + 2)
        self._lyapunov: dict[bytes, Lyapunov] = {}

    def lyapunov(self, u: np.ndarray) -> Lyapunov:
        """l1 at a solution u (remembered per point: monitors and results ask for it)."""
        key = np.asarray(u, dtype=float).tobytes()
        if key not in self._lyapunov:
            x, qr, qi, om, p = self.split(u)
            om = float(om)
            q = qr + 1j * qi if om >= 0 else qr - 1j * qi  # the conjugate pair: same point
            self._lyapunov[key] = lyapunov_coefficient(self.model, x, p, abs(om), q)
        return self._lyapunov[key]

    def split(self, u: np.ndarray):
        n = self.n
        p = self.base.copy()
        p[self.idx] = u[3 * n + 1:]
        return u[:n], u[n:2 * n], u[2 * n:3 * n], u[3 * n], p

    def pack(self, x, q, omega, alphas) -> np.ndarray:
        return np.r_[x, q.real, q.imag, omega, alphas]

    def residual(self, u: np.ndarray) -> np.ndarray:
        x, qr, qi, om, p = self.split(u)
        J = self.model.jac_x(x, p)
        cr, ci = self.c.real, self.c.imag
        r = np.r_[self.model.rhs(0.0, x, p), J @ qr + om * qi, J @ qi - om * qr,
                  cr @ qr + ci @ qi - 1.0, cr @ qi - ci @ qr]
        return r / self.row_scale

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        x, qr, qi, om, p = self.split(u)
        n, m = self.n, len(self.idx)
        model = self.model
        J = model.jac_x(x, p)
        fp = model.jac_p(x, p)[:, self.idx]
        Jp = model.jac_xp(x, p)[:, :, self.idx]
        eye, Z = np.eye(n), np.zeros((n, n))
        cr, ci = self.c.real, self.c.imag
        top = np.hstack([J, Z, Z, np.zeros((n, 1)), fp])
        row_r = np.hstack([model.jac_x_dir(x, p, qr), J, om * eye, qi[:, None],
                           np.einsum("ijk,j->ik", Jp, qr)])
        row_i = np.hstack([model.jac_x_dir(x, p, qi), -om * eye, J, -qr[:, None],
                           np.einsum("ijk,j->ik", Jp, qi)])
        norm = np.zeros((2, 3 * n + 1 + m))
        norm[0, n:2 * n], norm[0, 2 * n:3 * n] = cr, ci
        norm[1, n:2 * n], norm[1, 2 * n:3 * n] = -ci, cr
        return np.vstack([top, row_r, row_i, norm]) / self.row_scale[:, None]

    def set_row_scale(self, u: np.ndarray) -> None:
        """Scale rows by the norms of the unscaled Jacobian rows at ``u`` (relative tolerance)."""
        self.row_scale = np.ones(3 * self.n + 2)
        Jfull = self.jacobian(u)
        self.row_scale = np.maximum(np.linalg.norm(Jfull, axis=1), 1e-300)


#: pairs with |Re| < UNDAMPED |Im| are undamped modes, never taken as the default Hopf pair
#: while another exists (the axial and heave modes of the 9th-order gears: quadratic orifice
#: and undamped springs give them no linear damping)
UNDAMPED = 1e-6
#: mode labels of the shimmy pairs (the default Hopf pair is taken among these where a model
#: has them)
SHIMMY_MODES = ("torsional", "lateral")


def default_pair(model, p: Sequence[float], lam: np.ndarray, V: np.ndarray,
                 upper: np.ndarray) -> int:
    """Index of the default Hopf pair among ``upper`` (Im > 0): the shimmy pair (torsional or
    lateral by :func:`..linear.eigen.mode_label`) closest to the imaginary axis; for models
    without those labels, the pair closest to the axis, undamped ones (|Re| < ``UNDAMPED``
    |Im|) only if there is no other. (Near a Hopf point the undamped axial and heave pairs of
    the 9th-order gears sit closer to the axis than the shimmy pair.)"""
    inertias = mode_inertias(model, p)
    shimmy = np.array([k for k in upper
                       if mode_label(V[:, k], model.state_names, inertias) in SHIMMY_MODES], dtype=int)
    damped = upper[np.abs(lam.real[upper]) >= UNDAMPED * np.abs(lam.imag[upper])]
    cand = shimmy if shimmy.size else (damped if damped.size else upper)
    return int(cand[np.argmin(np.abs(lam.real[cand]))])


def start_guess(model, p: Sequence[float], x: np.ndarray | None = None,
                eigenvalue: complex | None = None) -> tuple[np.ndarray, complex, np.ndarray]:
    """(x*, lambda, v): equilibrium and the eigenpair nearest ``eigenvalue`` (default:
    :func:`default_pair`), v normalized to unit norm, Im(lambda) > 0."""
    p = np.asarray(p, dtype=float)
    x = solve_equilibrium(model, p) if x is None else np.asarray(x, dtype=float)
    lam, V, _ = sorted_eig(model.jac_x(x, p))
    upper = np.flatnonzero(lam.imag > 0)
    if upper.size == 0:
        raise HopfError(f"{model.name}: no complex eigenvalue pair at this point: no Hopf point")
    if eigenvalue is None:
        k = default_pair(model, p, lam, V, upper)
    else:
        target = complex(eigenvalue.real, abs(eigenvalue.imag))
        k = upper[np.argmin(np.abs(lam[upper] - target))]
    v = V[:, k] / np.linalg.norm(V[:, k])
    return x, complex(lam[k]), v


def make_hopf_point(model, system: HopfSystem, u: np.ndarray, free: str,
                    res: NewtonResult | None = None) -> HopfPoint:
    """A :class:`HopfPoint` (with l1 and mode) from a solution u of the extended system."""
    x, _, _, om, p = system.split(u)
    om = abs(float(om))
    ly = system.lyapunov(u)
    mode = mode_label(ly.q, model.state_names, mode_inertias(model, p))
    return HopfPoint(model.name, free, tuple(model.param_names), p.copy(), np.array(x), om,
                     ly.l1, ly.criticality, mode, ly.q, ly.p,
                     0.0 if res is None else res.residual_norm, 0 if res is None else res.iterations)


def refine_hopf(model, p: Sequence[float], free: str, x: np.ndarray | None = None,
                eigenvalue: complex | None = None, tol: float = 1e-11,
                max_iter: int = 30) -> HopfPoint:
    """Newton on the extended system for the Hopf point near ``p``, solving for ``free``.

    The start is the equilibrium at ``p`` and its eigenpair nearest ``eigenvalue`` (default:
    :func:`default_pair`, the shimmy pair nearest the axis), e.g. a crossing found by
    ``boundary``. ``tol`` bounds the row-scaled
    residual (Newton is damped: the start may be far). Raises :class:`HopfError` when
    Newton does not converge or the frequency collapses to 0.
    """
    x0, lam, v = start_guess(model, p, x, eigenvalue)
    system = HopfSystem(model, p, [free], v)  # c = v: c^H q = 1 at the start
    u0 = system.pack(x0, v, lam.imag, [float(np.asarray(p)[parameter_index(model, free, "free")])])
    system.set_row_scale(u0)
    res = newton(system.residual, system.jacobian, u0, tol=tol, max_iter=max_iter,
                 scale=np.maximum(np.abs(u0), 1.0), damped=True)
    if not res.converged:
        raise HopfError(f"{model.name}: Newton on the Hopf system did not converge from "
                        f"{free} = {u0[-1]:g} ({res.message}, scaled residual "
                        f"{res.residual_norm:.3g})")
    if abs(res.u[3 * model.n_states]) < 1e-9 * max(1.0, abs(lam.imag)):
        raise HopfError(f"{model.name}: the frequency went to 0 (a Bogdanov-Takens or zero "
                        f"eigenvalue point, not a Hopf point) near {free} = {res.u[-1]:g}")
    return make_hopf_point(model, system, res.u, free, res)


def hopf_points_from_boundary(model, boundary, p: Sequence[float] | None = None) -> tuple[
        list[HopfPoint], list[str]]:
    """Refine every complex crossing of a :class:`BoundaryResult` into a :class:`HopfPoint`.

    Returns (points, notes): real-eigenvalue crossings (divergence, not Hopf) and failed
    refinements are named in ``notes`` instead of being dropped silently.
    """
    base = model.param_vector() if p is None else np.asarray(p, dtype=float)
    if boundary.params:
        base = np.array([boundary.params.get(n, v) for n, v in zip(model.param_names, base,
                                                                   strict=True)])
    ia = parameter_index(model, boundary.along, "along")
    il = parameter_index(model, boundary.locate, "locate")
    points, notes = [], []
    for c in boundary.crossings:
        where = f"{boundary.along} = {c.along:g}, {boundary.locate} = {c.value:g}"
        if c.eigenvalue.imag == 0 or c.frequency_hz == 0:
            notes.append(f"real eigenvalue crossing at {where} (divergence): not a Hopf point")
            continue
        pc = base.copy()
        pc[ia], pc[il] = c.along, c.value
        try:
            points.append(refine_hopf(model, pc, boundary.locate,
                                      eigenvalue=complex(0.0, c.eigenvalue.imag)))
        except (HopfError, np.linalg.LinAlgError, RuntimeError) as exc:
            notes.append(f"Hopf refinement failed at {where}: {exc}")
    return points, notes
