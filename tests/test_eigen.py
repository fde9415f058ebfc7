"""Eigen-analysis: linear5 against a hand-built eq. (27), damping/frequency, left vectors,
mode labels, and the equilibrium solve (trivial for 5th order, a static stroke for 9th)."""

from __future__ import annotations

import numpy as np
import pytest

from nlgshimmy.analysis.linear.eigen import (
    damping_ratio,
    frequency_hz,
    jacobian_stack,
    modal_analysis,
    sorted_eigvals,
)
from nlgshimmy.analysis.linear.equilibrium import equilibrium_stack, solve_equilibrium


def eq27_by_hand(P: dict[str, float]) -> np.ndarray:
    """The repaired eq. (27) typed from the paper (docs/model.md), independent of model code."""
    s, c = np.sin(P["phi"]), np.cos(P["phi"])
    ee = (P["e"] + P["R"] * s) / c
    V, Fz, L, Iz, Ix, lg = P["V"], P["Fz"], P["L"], P["Iz"], P["Ix"], P["lg0"]
    ka, kl, cl = P["k_alpha"], P["k_lambda"], P["c_lambda"]
    return np.array([
        [0, 1, 0, 0, 0],
        [(-P["k_psi"] + Fz * ee * c * s) / Iz, (-P["c_psi"] - cl / V * c) / Iz, 0, 0,
         -Fz * (ka + 7 * ee * kl) * c / (Iz * L)],
        [0, 0, 0, 1, 0],
        [Fz * ee * c**2 / Ix, -cl * s / (Ix * V), -P["k_delta"] / Ix, -P["c_delta"] / Ix,
         -Fz * (ka * s + 7 * kl * (ee * s + lg * c)) / (Ix * L)],
        [V * c, (ee - P["h"]) * c, 0, lg, -V / L],
    ])


@pytest.mark.parametrize("V,Fz,k_lambda", [(5.0, 2e4, 0.002), (30.0, 6e4, 0.002),
                                           (80.0, 1.5e5, 0.002), (40.0, 5e4, 3.0)])
def test_linear5_eigenvalues_match_hand_built_eq27(compiled, V, Fz, k_lambda):
    m = compiled("linear5")
    p = m.param_vector(V=V, Fz=Fz, k_lambda=k_lambda)
    P = dict(zip(m.param_names, p, strict=True))
    ma = modal_analysis(m, p)
    expected = sorted_eigvals(eq27_by_hand(P))
    np.testing.assert_allclose(ma.eigenvalues, expected, rtol=1e-10, atol=1e-9)
    assert np.all(ma.x == 0)


def test_damping_ratio_and_frequency_of_an_oscillator():
    wn, zeta = 2 * np.pi * 12.0, 0.03  # 12 Hz, 3 %
    J = np.array([[0.0, 1.0], [-wn**2, -2 * zeta * wn]])
    lam = sorted_eigvals(J)
    np.testing.assert_allclose(damping_ratio(lam), [zeta, zeta], rtol=1e-12)
    np.testing.assert_allclose(frequency_hz(lam), wn * np.sqrt(1 - zeta**2) / (2 * np.pi), rtol=1e-12)
    assert damping_ratio(np.array([2.0 + 0j, -3.0 + 0j])).tolist() == [-1.0, 1.0]


@pytest.mark.parametrize("name", ["linear5", "nonlinear5", "somieski1997", "nonlinear9"])
def test_left_and_right_vectors(compiled, name):
    m = compiled(name)
    p = m.param_vector()
    ma = modal_analysis(m, p)
    J = m.jac_x(ma.x, p)
    np.testing.assert_allclose(J @ ma.right, ma.right * ma.eigenvalues, atol=1e-8 * np.abs(J).max())
    np.testing.assert_allclose(ma.left @ J, ma.eigenvalues[:, None] * ma.left,
                               atol=1e-8 * np.abs(J).max())
    np.testing.assert_allclose(np.einsum("ij,ji->i", ma.left, ma.right), 1.0, rtol=1e-9)
    assert np.all(np.diff(ma.eigenvalues.real) <= 0)


def test_modes_named_from_eigenvectors_at_zero_load(compiled):
    """With Fz = 0 the tyre does not couple torsion into the lateral DoF: the ~sqrt(k/I)
    modes are pure, so the labels can be checked against the uncoupled frequencies."""
    m = compiled("linear5")
    p = m.param_vector(Fz=0.0, V=40.0)
    P = dict(zip(m.param_names, p, strict=True))
    ma = modal_analysis(m, p)
    rows = ma.rows()
    w_lat, w_tor = np.sqrt(P["k_delta"] / P["Ix"]), np.sqrt(P["k_psi"] / P["Iz"])
    lateral = min(rows, key=lambda r: abs(r["imag"] - w_lat))
    torsional = min(rows, key=lambda r: abs(r["imag"] - w_tor))
    assert lateral["mode"] == "lateral" and abs(lateral["imag"] - w_lat) < 0.02 * w_lat
    assert torsional["mode"] == "torsional" and abs(torsional["imag"] - w_tor) < 0.1 * w_tor
    assert ma.stable and ma.critical() == rows[0]


def test_somieski_has_only_torsional_oscillation(compiled):
    m = compiled("somieski1997")
    ma = modal_analysis(m, m.param_vector())
    osc = [r for r in ma.rows() if r["frequency_Hz"] > 0]
    assert osc and {r["mode"] for r in osc} == {"torsional"}


def test_static_stroke_equilibrium_of_nonlinear9(compiled):
    m = compiled("nonlinear9")
    p = m.param_vector(Fz=6e4)
    x = solve_equilibrium(m, p)
    f = m.rhs(0.0, x, p)
    assert np.max(np.abs(f)) < 1e-8
    eta = x[m.state_index("eta")]
    assert 0 < eta < p[m.param_names.index("eta_m")]  # a stroke inside the gas spring
    # more load compresses more; the stack agrees with the single solve
    X = equilibrium_stack(m, np.array([p, m.param_vector(Fz=9e4)]))
    np.testing.assert_allclose(X[0], x, atol=1e-12)
    assert X[1, m.state_index("eta")] > eta


def test_equilibrium_stack_nan_where_no_equilibrium(compiled):
    m = compiled("nonlinear9")
    # a bottomed-out gas spring (tiny preload, n c_k = 0.5): no usable stroke below eta_m
    P = np.array([m.param_vector(Fz=1e6, F0=0.1, n=0.5), m.param_vector(Fz=5e4)])
    X = equilibrium_stack(m, P, failed="nan")
    assert np.all(np.isnan(X[0])) and np.all(np.isfinite(X[1]))
    with pytest.raises(RuntimeError, match="Newton did not"):
        equilibrium_stack(m, P)


def test_jacobian_stack_equals_single_calls(compiled, rng):
    m = compiled("nonlinear5")
    P = np.array([m.param_vector(V=v) for v in (10.0, 20.0, 30.0)])
    X = rng.normal(scale=1e-3, size=(3, m.n_states))
    J = jacobian_stack(m, X, P)
    for i in range(3):
        np.testing.assert_array_equal(J[i], m.jac_x(X[i], P[i]))
