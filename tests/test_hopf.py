"""Hopf points, first Lyapunov coefficients and Hopf curves against closed forms,
the linear boundary and time integration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nlgshimmy.analysis.bifurcation.continuation import ContinuationSettings
from nlgshimmy.analysis.bifurcation.hopf import (
    DEGENERATE,
    SUBCRITICAL,
    SUPERCRITICAL,
    HopfError,
    refine_hopf,
)
from nlgshimmy.analysis.bifurcation.hopf_curve import hopf_curve
from nlgshimmy.analysis.bifurcation.hopf_result import HopfAnalysis, hopf_analysis
from nlgshimmy.analysis.linear.boundary import stability_boundary
from nlgshimmy.analysis.linear.equilibrium import solve_equilibrium
from normal_forms import quadratic_hopf_a


@pytest.mark.parametrize("c3, b3", [(-1.5, 0.0), (0.7, 0.4), (-0.3, -2.0)])
def test_stuart_landau_l1_closed_form(normal_forms, c3, b3):
    m = normal_forms("stuart_landau")
    omega = 2.5
    h = refine_hopf(m, m.param_vector(mu=0.3, omega=omega, c3=c3, b3=b3), "mu")
    assert abs(h.value("mu")) < 1e-12 and h.omega == pytest.approx(omega, rel=1e-12)
    assert h.l1 == pytest.approx(2 * c3 / omega, rel=1e-10)
    assert h.criticality == (SUPERCRITICAL if c3 < 0 else SUBCRITICAL)
    assert np.vdot(h.q, h.q) == pytest.approx(1.0) and np.vdot(h.p_left, h.q) == pytest.approx(1.0)


def test_quadratic_terms_enter_l1_as_guckenheimer_holmes(normal_forms):
    m = normal_forms("quadratic_hopf")
    vals = dict(omega=1.3, c3=-0.2, a20=1.0, a11=1.0, a02=1.0, b20=0.3, b11=0.2, b02=1.0)
    h = refine_hopf(m, m.param_vector(mu=-0.05, **vals), "mu")
    a = quadratic_hopf_a(**vals)
    assert h.l1 == pytest.approx(2 * a / vals["omega"], rel=1e-10)
    # the quadratic terms alone flip the sign here: c3 = -0.2 is supercritical on its own
    assert a > 0 and h.criticality == SUBCRITICAL


def test_bautin_generalized_hopf_located_where_l1_changes_sign(normal_forms):
    m = normal_forms("bautin")
    start = refine_hopf(m, m.param_vector(mu=0.1, omega=2.0, c3=-0.8, c5=-1.0), "mu")
    curve = hopf_curve(m, start, along="c3", locate="mu", along_range=(-1.0, 1.0),
                       locate_range=(-1.0, 1.0))
    assert curve.status == ("bounds", "bounds")
    assert np.allclose(curve.locate_values, 0.0, atol=1e-12)  # the Hopf curve is mu = 0
    assert curve.along_values.min() == pytest.approx(-1.0) and curve.along_values.max() == pytest.approx(1.0)
    np.testing.assert_allclose(curve.l1, curve.along_values, rtol=1e-9, atol=1e-12)  # 2 c3 / omega
    (gh,) = curve.special
    assert gh.kind == "generalized Hopf" and gh.converged
    assert abs(gh.along) < 1e-9 and abs(gh.locate) < 1e-12
    assert {SUPERCRITICAL, SUBCRITICAL} <= set(curve.criticality)


def test_closed_hopf_curve_is_traced_once(normal_forms):
    m = normal_forms("ring_hopf")
    start = refine_hopf(m, m.param_vector(mu=0.5, b3=0.0, omega=2.0, c3=-1.0), "mu")
    assert start.value("mu") == pytest.approx(1.0)
    curve = hopf_curve(m, start, along="b3", locate="mu", along_range=(-2.0, 2.0),
                       locate_range=(-2.0, 2.0))
    assert curve.status == ("closed", "closed")
    np.testing.assert_allclose(np.hypot(curve.along_values, curve.locate_values), 1.0, rtol=1e-10)
    angle = np.unwrap(np.arctan2(curve.locate_values, curve.along_values))
    assert abs(angle[-1] - angle[0]) == pytest.approx(2 * np.pi, abs=0.2)  # once round
    assert set(curve.criticality) == {SUPERCRITICAL} and not curve.special


def test_no_complex_pair_is_a_clear_error(normal_forms):
    m = normal_forms("stuart_landau")
    with pytest.raises(HopfError, match="no complex eigenvalue pair"):
        refine_hopf(_RealModel(m), m.param_vector(), "mu")


class _RealModel:
    """A model wrapper whose Jacobian has only real eigenvalues (for the error path)."""

    def __init__(self, m):
        self._m = m
        self.name, self.state_names, self.param_names = m.name, m.state_names, m.param_names
        self.output_names, self.n_states = [], m.n_states

    def jac_x(self, x, p):
        return np.diag([-1.0, -2.0])

    def rhs(self, t, x, p):
        return np.zeros(2)

    def equilibrium_guess(self, p):
        return np.zeros(2)


def test_nonlinear5_hopf_curve_matches_boundary(compiled):
    m = compiled("nonlinear5")
    res = hopf_analysis(m, [10.0, 30.0, 100.0], locate_range=(0.0, 2e5))
    # 5 crossings seed 2 curves: the ones at V = 30 (and 100) lie on the curves from V = 10
    assert len(res.points) == 5
    assert len(res.curves) == 2 and not any(c.failed for c in res.curves)
    lateral = next(c for c in res.curves if set(c.mode) == {"lateral"})
    assert lateral.along_values.min() == pytest.approx(10.0)
    assert lateral.along_values.max() == pytest.approx(100.0)
    sel = np.linspace(0, len(lateral) - 1, 9).astype(int)
    b = stability_boundary(m, lateral.along_values[sel], locate_range=(0.0, 2e5), rtol=1e-9,
                           neutral_tol=1e-12)
    for k in sel:
        same = [c for c in b.crossings if c.along == lateral.along_values[k]
                and abs(2 * np.pi * c.frequency_hz - lateral.omega[k]) < 1e-3 * lateral.omega[k]]
        assert len(same) == 1
        assert same[0].value == pytest.approx(lateral.locate_values[k], rel=1e-6)


@pytest.mark.parametrize("past", [0.0, 0.01])
def test_nonlinear5_l1_matches_amplitude_law_of_time_integration(compiled, past):
    """Near the Hopf point d|z|/dt = mu |z| + omega l1 |z|^3, i.e. u = 1/|z|^2 obeys
    u(t) = u0 e^(-2 mu t) - 2 omega l1 (1 - e^(-2 mu t)) / (2 mu).

    At the point (mu = 0) and 1 % of Fz past it (mu from the eigenvalue there), f is
    integrated (scipy DOP853, independent of the code under test) from x* + 2 Re(r0 q) for
    r0 = 0.5 and 1, and l1 is fitted from |z| = |<p, x - x*>|. The fit carries an O(r0^2)
    error from the quintic terms, removed by Richardson extrapolation to r0 = 0.
    """
    m = compiled("nonlinear5")
    h = refine_hopf(m, m.param_vector(V=30.0, Fz=5.0e4), "Fz")
    assert h.mode == "lateral" and h.criticality == SUPERCRITICAL
    p = h.p.copy()
    p[m.param_names.index("Fz")] *= 1 + past
    x_eq = solve_equilibrium(m, p)
    lam = np.linalg.eigvals(m.jac_x(x_eq, p))
    mu = float(lam[np.argmin(np.abs(lam - 1j * h.omega))].real)
    assert mu > 1e-4 if past else abs(mu) < 1e-9
    fitted = []
    for r0 in (0.5, 1.0):
        T = 0.5 / (-2 * h.omega * h.l1 * r0**2)  # 1/|z|^2 grows by ~50 %
        t = np.linspace(0.0, T, 2001)
        sol = solve_ivp(lambda _t, x: m.rhs(0.0, x, p), (0.0, T), x_eq + 2 * np.real(r0 * h.q),
                        method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t)
        u = 1 / np.abs(np.conj(h.p_left) @ (sol.y - x_eq[:, None])) ** 2
        decay = np.exp(-2 * mu * t)
        g = -np.expm1(-2 * mu * t) / (2 * mu) if mu != 0 else t
        slope = np.sum((u - u[0] * decay) * g) / np.sum(g * g)  # = -2 omega l1
        fitted.append(-slope / (2 * h.omega))
    assert fitted[0] == pytest.approx(h.l1, rel=0.06)  # O(r0^2) off at r0 = 0.5
    # past the point the local cubic coefficient differs from l1 at the point by O(past)
    assert (4 * fitted[0] - fitted[1]) / 3 == pytest.approx(h.l1, rel=0.01 + 0.5 * past)


def test_nonlinear9_l1_matches_cvodes_amplitude_decay(compiled):
    """The same law at a Hopf point of the 9th-order model (moving static stroke), from
    CasADi's CVODES on the generated ``dae`` (the stiff axial mode rules out DOP853). The
    contact-load variant (the recorded onset is its; the airframe-loaded nonlinear9's lateral
    onset here is 72.42 kN, the heave pair adding one more neutral mode)."""
    import casadi as ca

    m = compiled("nonlinear9_contact")
    # from 3.5 % below the lateral onset; the lateral pair is named (the default, the pair of
    # largest real part, is the neutral axial mode)
    h = refine_hopf(m, m.param_vector(V=50.0, Fz=7.0e4), "Fz", eigenvalue=110j)
    assert h.mode == "lateral" and h.criticality == SUPERCRITICAL
    assert h.value("Fz") == pytest.approx(72540.05, rel=1e-6)
    assert h.x[m.state_index("eta")] > 0  # the static stroke is part of the Hopf system
    fitted = []
    for r0 in (0.5, 1.0):
        T = 0.3 / (-2 * h.omega * h.l1 * r0**2)
        t = np.linspace(0.0, T, 2001)
        integ = ca.integrator("hopf_check", "cvodes", m.casadi_function("dae"), 0.0, t[1:],
                              {"abstol": 1e-14, "reltol": 1e-10, "max_num_steps": 10**6})
        x0 = h.x + 2 * np.real(r0 * h.q)
        X = np.c_[x0, np.array(integ(x0=x0, p=h.p)["xf"])]
        u = 1 / np.abs(np.conj(h.p_left) @ (X - h.x[:, None])) ** 2
        fitted.append(-np.polyfit(t, u, 1)[0] / (2 * h.omega))
    assert fitted[0] == pytest.approx(h.l1, rel=0.03)
    assert (4 * fitted[0] - fitted[1]) / 3 == pytest.approx(h.l1, rel=0.005)


def test_linear5_l1_is_zero_degenerate(compiled):
    m = compiled("linear5")
    b = stability_boundary(m, [30.0])
    res = hopf_analysis(m, [30.0], curves=False)
    assert len(res.points) == len([c for c in b.crossings if c.frequency_hz > 0]) > 0
    assert all(h.criticality == DEGENERATE and abs(h.l1) < 1e-12 for h in res.points)


def test_save_load_roundtrip(compiled, tmp_path):
    m = compiled("nonlinear5")
    res = hopf_analysis(m, [20.0, 40.0], locate_range=(0.0, 2e5),
                        settings=ContinuationSettings(h0=0.01, h_max=0.05, max_steps=100))
    res.save(tmp_path)
    back = HopfAnalysis.load(tmp_path)
    assert back.model_hash == m.hash and back.params["V"] == res.params["V"]
    assert len(back.curves) == len(res.curves) and len(back.points) == len(res.points)
    for a, b in zip(back.curves, res.curves, strict=True):
        np.testing.assert_array_equal(a.along_values, b.along_values)
        np.testing.assert_array_equal(a.locate_values, b.locate_values)
        assert a.criticality == b.criticality and a.status == b.status
    np.testing.assert_array_equal(back.points[0].q, res.points[0].q)
    back.plot()


def test_failing_hopf_continuation_keeps_its_last_good_point(compiled):
    """A corrector that cannot converge (1 iteration to 1e-14) ends both sides at the start."""
    m = compiled("nonlinear5")
    start = refine_hopf(m, m.param_vector(V=30.0, Fz=5.0e4), "Fz")
    bad = ContinuationSettings(h0=0.01, h_min=1e-3, max_iter=1, tol=1e-14)
    curve = hopf_curve(m, start, along_range=(10.0, 100.0), locate_range=(0.0, 2e5), settings=bad)
    assert curve.status == ("step_too_small", "step_too_small") and curve.failed
    assert len(curve) == 1 and curve.along_values[0] == pytest.approx(30.0)
    assert curve.locate_values[0] == pytest.approx(start.value("Fz"), rel=1e-12)
    assert "corrector failed" in curve.messages[0]


def test_bogdanov_takens_end_is_reported(normal_forms):
    """Continuing mu = 0 of Stuart-Landau in omega towards 0 stops where omega vanishes."""
    m = normal_forms("stuart_landau")
    start = refine_hopf(m, m.param_vector(mu=0.1, omega=0.5, c3=-1.0), "mu")
    curve = hopf_curve(m, start, along="omega", locate="mu", along_range=(1e-9, 1.0),
                       locate_range=(-1.0, 1.0))
    assert curve.status[0] == "stopped" and "Bogdanov-Takens" in curve.messages[0]
    assert curve.status[1] == "bounds" and curve.along_values.max() == pytest.approx(1.0)


def test_cli_hopf_writes_results(tmp_path, capsys):
    from nlgshimmy.cli import main

    assert main(["hopf", "--model", "nonlinear5", "--values", "20,60", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "2 curve(s)" in out and "supercritical" in out
    for name in ("hopf_points.csv", "hopf_curves.csv", "hopf_special.csv", "hopf.json", "hopf.png"):
        assert (tmp_path / name).is_file()
    res = HopfAnalysis.load(tmp_path)
    assert res.model == "nonlinear5" and {c.status for c in res.curves} == {("bounds", "bounds")}


@pytest.mark.parametrize("argv, match", [
    (["--along", "nope", "--values", "10"], "parameter 'nope' does not exist"),
    (["--values", "-5"], "outside its valid range"),
    (["--values", "10", "--h-max", "2"], "--h-max must be in"),
    (["--values", "10", "--set", "V=3"], "conflicts with --along V"),
])
def test_cli_hopf_bad_input(tmp_path, capsys, argv, match):
    from nlgshimmy.cli import main

    assert main(["hopf", "--model", "nonlinear5", *argv, "--out", str(tmp_path)]) == 2
    assert match in capsys.readouterr().err
