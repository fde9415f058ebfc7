"""Oleo-pneumatic shock absorber (seed eqs. 9-16). SI units.

Sympy force laws for the 9th-order models, their numeric twins used by the static
equilibrium helper, and the bearing normal force N of the friction law. Every choice
is explained in ``docs/ninth_order.md``.
"""

from __future__ import annotations

import math

import sympy as sp
from sympy.physics.vector import Vector


class GasSpringError(ValueError):
    """No static stroke exists, or it lies at/beyond the gas spring's singular eta_m."""


# --- gas spring, eq. (9) -----------------------------------------------------------------
def gas_spring_force(eta, F0, eta_m, n, c_k) -> sp.Expr:
    """F_gas = F0 (1 - eta/eta_m)^(-n c_k) [N]; singular at eta = eta_m (guard: gas_margin)."""
    return F0 * (1 - eta / eta_m) ** (-n * c_k)


def gas_margin(eta, eta_m) -> sp.Expr:
    """1 - eta/eta_m [-]: the gas spring is defined while this is > 0."""
    return 1 - eta / eta_m


def gas_spring_energy(eta, F0, eta_m, n, c_k) -> sp.Expr:
    """Potential of eq. (9), zero at eta = 0 [J] (log form for n c_k = 1)."""
    g = n * c_k
    general = F0 * eta_m / (g - 1) * ((1 - eta / eta_m) ** (1 - g) - 1)
    isothermal = -F0 * eta_m * sp.log(1 - eta / eta_m)
    return sp.Piecewise((isothermal, sp.Eq(g, 1)), (general, True))


def static_stroke(F_axial: float, F0: float, eta_m: float, n: float, c_k: float,
                  k_topout: float | None = None) -> float:
    """The stroke where the gas spring carries the axial load F_axial [N] (eq. 9 inverted).

    eta = eta_m (1 - (F0 / F_axial)^(1/(n c_k))) for F_axial >= F0. Below the preload the
    strut rests on the top-out stop: with ``k_topout`` [N/m] the balance
    F_gas(eta) = F_axial + k_topout (-eta) is solved for eta <= 0; without it the gas-only
    (negative, unphysical) stroke is returned. Raises :class:`GasSpringError` when no
    finite stroke exists or it is numerically at the singularity eta_m.
    """
    if k_topout is not None and F_axial < F0:
        from scipy.optimize import brentq

        def balance(eta):
            return F0 * (1 - eta / eta_m) ** (-n * c_k) - F_axial + k_topout * eta

        lo = topped_out_stroke(F_axial, F0, eta_m, n, c_k, k_topout) * 2 - 1e-12
        return brentq(balance, lo, 0.0, xtol=1e-15, rtol=1e-14)
    if not F_axial > 0:
        raise GasSpringError(
            f"no static stroke: the axial load on the gas spring is {F_axial:g} N; the gas "
            "spring force F0 (1 - eta/eta_m)^(-n c_k) is > 0 for every stroke, so a load "
            "> 0 is needed (check Fz > 0 and |phi + beta| < pi/2)"
        )
    margin = (F0 / F_axial) ** (1.0 / (n * c_k))
    if margin < 1e-9:
        raise GasSpringError(
            f"static stroke at the gas-spring singularity: 1 - eta/eta_m = {margin:.3g} for "
            f"an axial load {F_axial:g} N (F0 = {F0:g} N, n c_k = {n * c_k:g}); the shock "
            "absorber is bottomed out and eq. (9) has no usable equilibrium"
        )
    return eta_m * (1.0 - margin)


# --- top-out stop ------------------------------------------------------------------------
def topout_force(eta, k_topout) -> sp.Expr:
    """Force of the top-out stop on the piston, k_topout max(0, -eta) >= 0 [N] (pushes
    towards compression); zero for eta >= 0. Holds the extended strut when the load is below
    the gas preload F0 (not in the paper, whose loads always compress the strut)."""
    return k_topout * sp.Max(0, -eta)


def topout_energy(eta, k_topout) -> sp.Expr:
    """Potential of the top-out stop, k_topout max(0, -eta)^2 / 2 [J]."""
    return k_topout * sp.Max(0, -eta) ** 2 / 2


def topped_out_stroke(F_axial, F0, eta_m, n, c_k, k_topout):
    """Linearized stroke on the top-out stop, -(F0 - F_axial) / (k_topout + n c_k F0/eta_m)
    [m] (<= 0 for F_axial <= F0); works on sympy expressions and floats."""
    return -(F0 - F_axial) / (k_topout + n * c_k * F0 / eta_m)


# --- orifice damping, eq. (10) -------------------------------------------------------------
def orifice_force(eta_dot, d) -> sp.Expr:
    """F_d = d eta_dot^2 sign(eta_dot) = d eta_dot |eta_dot| [N] (C^1, no sign node)."""
    return d * eta_dot * sp.Abs(eta_dot)


# --- Coulomb friction torque, eqs. (11)-(16) -----------------------------------------------
def coulomb_torque(psi_dot, eta_dot, N, mu, F_s, r_p, v_eps) -> sp.Expr:
    """T_CLM = -r_p (mu N + F_s) r_p psi_dot / sqrt(r_p^2 psi_dot^2 + eta_dot^2 + v_eps^2).

    Eq. (16) with the dots restored (model-notes) and the 0/0 at rest regularized by the
    velocity scale v_eps [m/s]. It opposes the relative rotation psi_dot of the lower strut
    in the cylinder, so T_CLM * psi_dot <= 0 whenever mu N + F_s >= 0.
    """
    return -r_p * (mu * N + F_s) * r_p * psi_dot / sp.sqrt(
        r_p**2 * psi_dot**2 + eta_dot**2 + v_eps**2
    )


def axial_friction_force(psi_dot, eta_dot, N, mu, F_s, r_p, v_eps) -> sp.Expr:
    """Axial component F_a of the bearing friction, eq. (15), on the piston [N]:
    -(mu N + F_s) eta_dot / sqrt(r_p^2 psi_dot^2 + eta_dot^2 + v_eps^2), regularized like
    :func:`coulomb_torque`; it opposes the stroke rate (F_a * eta_dot <= 0 for mu N + F_s >= 0)."""
    return -(mu * N + F_s) * eta_dot / sp.sqrt(r_p**2 * psi_dot**2 + eta_dot**2 + v_eps**2)


def smooth_norm(x, y, eps) -> sp.Expr:
    """sqrt(x^2 + y^2 + eps^2) - eps: >= 0, smooth, within eps of the Euclidean norm."""
    return sp.sqrt(x**2 + y**2 + eps**2) - eps


def bearing_reactions(W, contact_from_attach: Vector, force: Vector, moment: Vector,
                      l_b, spacing, N_eps):
    """Radial reactions of the two strut bearings on the lower strut, quasi-statically.

    The lower strut (piston, fork, wheel: the body W) takes the contact-patch force
    ``force`` at C and the moment ``moment``; it is held radially by the lower (gland)
    bearing B_L, fixed in the cylinder at ``l_b`` below P_T on the strut axis, and by the
    upper bearing on the piston head, ``spacing`` (= b0 + eta) above B_L. Axial loads go
    through the gas spring and the torque about the axis through the torque links, so
    only transverse components (W.x, W.y) load the bearings. Inertia of the lower strut
    is neglected in this balance.

    Returns ``(N, R_lower, R_upper)`` with N = |R_lower| + |R_upper| (smoothed norms).
    """
    r_CB = contact_from_attach + l_b * W.z  # C relative to B_L
    M_B = r_CB.cross(force) + moment  # moment of the tyre loads about B_L
    Mx, My = M_B.dot(W.x), M_B.dot(W.y)
    Fx, Fy = force.dot(W.x), force.dot(W.y)
    # upper bearing at B_L + spacing W.z: spacing W.z x R_U + M_B (transverse) = 0
    Ux, Uy = -My / spacing, Mx / spacing
    Lx, Ly = -Fx - Ux, -Fy - Uy
    N = smooth_norm(Lx, Ly, N_eps) + smooth_norm(Ux, Uy, N_eps)
    return N, (Lx, Ly), (Ux, Uy)


def normalized_torque_eq19(omega_t: float, sigma: float) -> float:
    """Eq. (19) normalized: T_CLM / T_CLM_max = -cos / sqrt(cos^2 + sigma^2) (math only)."""
    c = math.cos(omega_t)
    if sigma == 0:
        return -math.copysign(1.0, c) if c != 0 else 0.0
    return -c / math.sqrt(c * c + sigma * sigma)
