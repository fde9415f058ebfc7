"""nonlinear9 / coulomb9 (seed Cases 3-4): statics, reduction to nonlinear5, energy, data.

Tolerances are stated where used; docs/ninth_order.md explains the physics being tested.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from nlgshimmy.model import get_model
from nlgshimmy.model import nonlinear9 as n9
from nlgshimmy.model import shock_absorber as sa
from nlgshimmy.model import tyre_vertical as tv
from nlgshimmy.model.parameters import load_parameter_set

LAT9 = [0, 1, 2, 3, 8]  # psi, psi_dot, delta, delta_dot, lambda in the 9-state vector
SYM9 = [4, 5, 6, 7]  # beta, beta_dot, eta, eta_dot


@pytest.fixture(scope="module")
def base():
    return load_parameter_set("seed-table1")


def static_state(se):
    x = np.zeros(9)
    x[4], x[6] = se["beta"], se["eta"]
    return x


def matching_nonlinear5(base_set, se):
    """nonlinear5 parameters that freeze the 9th-order gear at (beta = 0, eta): the gear
    length and the roll inertia at that stroke."""
    Ix = base_set["Ix"] + base_set["m_u"] * ((base_set["l_u"] - se["eta"]) ** 2
                                             - base_set["l_u"] ** 2)
    return base_set.with_values(lg0=se["lg"], Ix=Ix)


def test_state_order_and_names():
    for name in ("nonlinear9_contact", "coulomb9_contact"):
        m = get_model(name)
        assert m.state_names == ["psi", "psi_dot", "delta", "delta_dot", "beta", "beta_dot",
                                 "eta", "eta_dot", "lambda"]
        for out in ("lg", "delta_star", "beta_star", "T_CLM", "N_bearing", "friction_power",
                    "gas_margin", "tyre_deflection"):
            assert out in m.outputs
    assert "LINEAR ANALYSIS" in get_model("coulomb9_contact").notes


# --- static equilibrium ----------------------------------------------------------------------
@pytest.mark.parametrize("Fz", [2e4, 5e4, 1e5, 2e5])
def test_static_equilibrium(Fz, base, compiled):
    ps = base.with_values(Fz=Fz)
    se = n9.static_equilibrium(ps.values)
    v = ps.values
    # the stroke solves the gas-spring balance with the axial component of Fz
    F_gas = v["F0"] * (1 - se["eta"] / v["eta_m"]) ** (-v["n"] * v["c_k"])
    assert F_gas == pytest.approx(Fz * math.cos(v["phi"] + se["beta"]), rel=1e-12)
    # and the tyre deflection solves the (scaled) tyre curve under Fz
    curve = tv.read_curve()
    assert curve.force_at(se["d_t"], v["tyre_scale"]) == pytest.approx(Fz, rel=1e-12)
    # model-notes' claim: static stroke 0.55-0.59 m for Fz = 2e4-2e5 N (near eta_m = 0.6)
    assert 0.55 < se["eta"] < 0.595
    for name in ("nonlinear9_contact", "coulomb9_contact"):
        m = compiled(name)
        p = m.param_vector(ps)
        x = static_state(se)
        f = m.rhs(0.0, x, p)
        # accelerations at equilibrium vs the size of the balanced terms (Fz/m_u, ...)
        assert np.max(np.abs(f)) < 1e-9 * Fz / v["m_u"]
        guess = m.equilibrium_guess(p)
        # the explicit guess (two fixed-point steps) is a start point: within 1 % in beta
        assert abs(guess[6] - se["eta"]) < 1e-6 and abs(guess[4] - se["beta"]) < 1e-2 * se["beta"]
        y = m.output_dict(x, p)
        assert y["gas_margin"] == pytest.approx(1 - se["eta"] / v["eta_m"], rel=1e-12)
        assert y["lg"] == pytest.approx(se["lg"], rel=1e-12)
        assert y["tyre_deflection"] == pytest.approx(se["d_t"], rel=1e-12)


@pytest.mark.parametrize("name", ["nonlinear9_contact", "coulomb9_contact"])
def test_analysis_newton_finds_the_static_equilibrium(name, base, compiled):
    """The numeric-only Newton (analysis.linear.equilibrium, from the model's guess) lands on the
    model-side helper's (beta*, eta*), including loads below F0/cos(phi), where the strut
    rests on its top-out stop (eta* slightly < 0)."""
    from nlgshimmy.analysis.linear.equilibrium import solve_equilibrium

    m = compiled(name)
    for Fz in (0.0, 900.0, 2e4, 2e5, 1e6):
        ps = base.with_values(Fz=Fz)
        x = solve_equilibrium(m, m.param_vector(ps))
        se = n9.static_equilibrium(ps.values)
        np.testing.assert_allclose(x, static_state(se), rtol=1e-9, atol=1e-14)
    eta_900 = n9.static_equilibrium(base.with_values(Fz=900.0).values)["eta"]
    k_stop = base["k_topout"]
    # on the stop: F_gas(eta) = F_axial + k_stop (-eta), so -eta ~ (F0 - F_axial) / k_stop
    axial = 900.0 * np.cos(base["phi"])
    assert -eta_900 == pytest.approx((base["F0"] - axial) / k_stop, rel=0.01)


def test_static_strokes_increase_with_Fz(base):
    etas = [n9.static_equilibrium(base.with_values(Fz=F).values)["eta"]
            for F in (2e4, 5e4, 1e5, 2e5)]
    assert all(a < b for a, b in zip(etas, etas[1:], strict=False))


def test_static_equilibrium_errors(base):
    with pytest.raises(sa.GasSpringError, match="axial load"):  # gas spring alone, no stop
        sa.static_stroke(0.0, base["F0"], base["eta_m"], base["n"], base["c_k"])
    # n c_k = 0.5: the margin (F0/Fz)^2 ~ 1e-16 is at the singularity -> a clear error
    with pytest.raises(sa.GasSpringError, match="singularity"):
        n9.static_equilibrium(base.with_values(Fz=1e6, F0=0.1, n=0.5).values)


def test_gas_spring_singularity_gives_nan_and_margin(base, compiled):
    """Beyond eta_m the RHS is NaN (no silent numbers); gas_margin <= 0 flags it."""
    m = compiled("nonlinear9_contact")
    p = m.param_vector(base)
    x = np.zeros(9)
    x[6] = 1.01 * base["eta_m"]
    assert np.isnan(m.rhs(0.0, x, p)[7])
    assert m.output_dict(x, p)["gas_margin"] < 0


# --- reduction to nonlinear5 -----------------------------------------------------------------
def test_frozen_beta_eta_equations_equal_nonlinear5(base, compiled, rng):
    """At beta = beta_dot = 0, eta = const, eta_dot = 0 the lateral rows ARE nonlinear5's
    with lg0 -> l_g(eta) and Ix -> Ix(eta) (relative 1e-12)."""
    m9, m5 = compiled("nonlinear9_contact"), compiled("nonlinear5")
    se = n9.static_equilibrium(base.values)
    p9 = m9.param_vector(base)
    se0 = dict(se)
    se0["lg"] = base["lg0"] - se["eta"] - se["d_t"] * math.cos(base["phi"])  # at beta = 0
    p5 = m5.param_vector(matching_nonlinear5(base, se0))
    for _ in range(10):
        x5 = rng.uniform(-1, 1, 5) * np.array([0.05, 2.0, 0.005, 0.2, 0.02])
        x9 = np.zeros(9)
        x9[LAT9] = x5
        x9[6] = se["eta"]
        f9, f5 = m9.rhs(0, x9, p9), m5.rhs(0, x5, p5)
        np.testing.assert_allclose(f9[LAT9], f5, rtol=1e-12, atol=1e-12 * np.max(np.abs(f5)))


@pytest.mark.parametrize("k_beta,rtol", [(1e9, 1e-4), (5.5e6, 2e-2)])
def test_linearization_reproduces_nonlinear5(k_beta, rtol, base, compiled):
    """Jacobian at the static equilibrium: lateral block = nonlinear5's (stiff beta: 1e-4;
    Table 1 k_beta, beta* ~ 1e-3 rad: 2e-2), and lateral/symmetric blocks decouple."""
    m9, m5 = compiled("nonlinear9_contact"), compiled("nonlinear5")
    ps = base.with_values(k_beta=k_beta)
    se = n9.static_equilibrium(ps.values)
    J9 = m9.jac_x(static_state(se), m9.param_vector(ps))
    J5 = m5.jac_x(np.zeros(5), m5.param_vector(matching_nonlinear5(base, se)))
    scale = np.abs(J5) + 1e-9 * np.max(np.abs(J5))
    assert np.max(np.abs(J9[np.ix_(LAT9, LAT9)] - J5) / scale) < rtol
    assert np.max(np.abs(J9[np.ix_(LAT9, SYM9)])) == 0.0
    assert np.max(np.abs(J9[np.ix_(SYM9, LAT9)])) == 0.0
    ev5 = np.sort_complex(np.linalg.eigvals(J5))
    ev9 = np.linalg.eigvals(J9[np.ix_(LAT9, LAT9)])
    ev9 = np.sort_complex(ev9)
    assert np.max(np.abs(ev9 - ev5) / np.abs(ev5)) < rtol


def _simulate(model, x0, p, t_end, rtol=1e-9, atol=1e-12, t_eval=None):
    sol = solve_ivp(lambda t, x: model.rhs(t, x, p), (0.0, t_end), x0, method="Radau",
                    jac=lambda t, x: model.jac_x(x, p), rtol=rtol, atol=atol, t_eval=t_eval)
    assert sol.status == 0, sol.message
    return sol


def test_time_response_reproduces_nonlinear5(base, compiled):
    """0.5 s from psi(0) = 0.02 rad with a stiff strut in pitch (k_beta = 1e9): psi, delta*,
    lambda agree with nonlinear5 within 1e-4 of their peaks (eta moves only at 2nd order)."""
    m9, m5 = compiled("nonlinear9_contact"), compiled("nonlinear5")
    ps = base.with_values(k_beta=1e9)
    se = n9.static_equilibrium(ps.values)
    x9 = static_state(se)
    x9[0] = 0.02
    x5 = np.zeros(5)
    x5[0] = 0.02
    T = np.linspace(0.0, 0.5, 251)
    s9 = _simulate(m9, x9, m9.param_vector(ps), 0.5, t_eval=T)
    s5 = _simulate(m5, x5, m5.param_vector(matching_nonlinear5(base, se)), 0.5, t_eval=T)
    for i9, i5 in ((0, 0), (2, 2), (8, 4)):
        peak = np.max(np.abs(s5.y[i5]))
        assert np.max(np.abs(s9.y[i9] - s5.y[i5])) < 1e-4 * peak


# --- energy ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def energy_fn():
    T, V, states = n9.energy_expressions(friction=True, airframe=False)
    params = get_model("coulomb9_contact").params
    return sp.lambdify([states, params], T + V, "numpy")


def _energy_run(compiled, energy_fn, base, name, **over):
    """Tyre forces off (no V-driven terms), a perturbed start; E(t) over 0.4 s."""
    ps = base.with_values(k_lambda=0.0, k_alpha=0.0, c_lambda=0.0, **over)
    se = n9.static_equilibrium(ps.values)
    x0 = static_state(se)
    x0[[0, 1, 2, 3, 4, 5, 6, 7]] += [0.02, 0.5, 0.002, 0.05, 0.001, 0.05, -0.004, 0.05]
    m = compiled(name)
    p = m.param_vector(ps)
    pc = compiled("coulomb9_contact").param_vector(ps)  # energy_fn takes coulomb9's parameter order
    sol = _simulate(m, x0, p, 0.4, rtol=1e-10, atol=1e-13, t_eval=np.linspace(0, 0.4, 801))
    E = np.array([energy_fn(sol.y[:, k], pc) for k in range(sol.y.shape[1])])
    E_static = energy_fn(static_state(se), pc)
    return E, E[0] - E_static, sol, m, p


def test_energy_conserved_without_dissipation(compiled, energy_fn, base):
    E, dE, *_ = _energy_run(compiled, energy_fn, base, "nonlinear9_contact",
                            c_psi=0.0, c_delta=0.0, c_beta=0.0, d=0.0)
    assert dE > 1.0  # the perturbation carries energy [J]
    assert np.max(np.abs(E - E[0])) < 1e-6 * dE


@pytest.mark.parametrize("name", ["nonlinear9_contact", "coulomb9_contact"])
def test_energy_never_increases_with_dissipation(name, compiled, energy_fn, base):
    E, dE, sol, m, p = _energy_run(compiled, energy_fn, base, name)
    assert np.all(np.diff(E) <= 1e-7 * dE)
    assert E[-1] < E[0] - 0.05 * dE  # and it really dissipates
    if name == "coulomb9_contact":
        fp = m.output_names.index("friction_power")
        power = np.array([m.outputs(sol.y[:, k], p)[fp] for k in range(sol.y.shape[1])])
        assert np.all(power <= 0.0) and np.min(power) < -1.0


# --- tyre vertical curve data ---------------------------------------------------------------
def test_tyre_curve_fit_and_replacement(tmp_path):
    curve = tv.read_curve()
    assert curve.max_fit_error() < 20.0  # N, the data are rounded to 10 N
    d = curve.deflection_at(5e4, 5.0)
    assert curve.force_at(d, 5.0) == pytest.approx(5e4, rel=1e-12)
    stiff = tmp_path / "stiff.csv"
    stiff.write_text("deflection_m,force_N\n0.0,0\n0.01,4000\n0.02,8000\n0.03,12000\n")
    c2 = tv.read_curve(stiff)
    assert c2.k1 == pytest.approx(4e5, rel=1e-9) and abs(c2.k2) < 1e-3
    Fz, s = sp.symbols("Fz s", positive=True)
    e1, e2 = tv.deflection_expr(Fz, s, curve), tv.deflection_expr(Fz, s, c2)
    assert sp.srepr(e1) != sp.srepr(e2)  # the data are part of the equations (hash)
    assert float(e2.subs({Fz: 2e4, s: 5.0})) == pytest.approx(2e4 / 5 / 4e5, rel=1e-6)


@pytest.mark.parametrize("text,match", [
    ("deflection_m,force_N\n0.0,0\n", "at least 2"),
    ("deflection_m,force_N\n0.0,0\n0.02,x\n0.03,1\n", "not two numbers"),
    ("deflection_m,force_N\n0.02,10\n0.01,5\n0.03,20\n", "increase"),
    ("deflection_m,force_N\n0.01,100\n0.02,150\n0.03,160\n", "stiffening"),
])
def test_tyre_curve_errors(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(tv.TyreCurveError, match=match):
        tv.read_curve(path)
    with pytest.raises(tv.TyreCurveError, match="does not exist"):
        tv.read_curve(tmp_path / "missing.csv")
