"""Coulomb friction torque of coulomb9 (seed eqs. 11-19, Case 4) and the Figure 5 module."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from nlgshimmy.analysis.figures import friction_figure as ff
from nlgshimmy.model import get_model
from nlgshimmy.model import nonlinear9 as n9
from nlgshimmy.model import shock_absorber as sa
from nlgshimmy.model.parameters import load_parameter_set


@pytest.fixture(scope="module")
def base():
    return load_parameter_set("seed-table1")


@pytest.fixture(scope="module")
def c9(compiled):
    return compiled("coulomb9_contact")


def _static(ps):
    se = n9.static_equilibrium(ps.values)
    x = np.zeros(9)
    x[4], x[6] = se["beta"], se["eta"]
    return x


def _out(model, x, p, name):
    return model.outputs(x, p)[model.output_names.index(name)]


def test_friction_never_does_positive_work(c9, base, rng):
    """friction_power = T_CLM psi_dot <= 0 at 2000 random states (rates of both signs,
    tyre loaded laterally, strokes around the static one)."""
    p = c9.param_vector(base)
    x0 = _static(base)
    scale = np.array([0.05, 5.0, 0.005, 0.5, 0.003, 0.5, 0.01, 0.5, 0.03])
    worst = -np.inf
    for _ in range(2000):
        x = x0 + scale * rng.uniform(-1, 1, 9)
        y = c9.output_dict(x, p)
        assert y["friction_power"] == pytest.approx(y["T_CLM"] * x[1], rel=1e-12, abs=1e-300)
        assert y["N_bearing"] >= 0.0
        worst = max(worst, y["friction_power"])
    assert worst <= 0.0


def test_coulomb9_without_friction_is_nonlinear9(c9, base, compiled, rng):
    """mu = F_s = 0 removes the torque: coulomb9's RHS equals nonlinear9's (Case 4 -> 3)."""
    m9 = compiled("nonlinear9_contact")
    ps = base.with_values(mu=0.0, F_s=0.0)
    p, p9 = c9.param_vector(ps), m9.param_vector(ps)
    x0 = _static(ps)
    for _ in range(10):
        x = x0 + np.array([0.05, 2, 0.005, 0.3, 0.002, 0.3, 0.005, 0.3, 0.02]) * rng.uniform(
            -1, 1, 9)
        np.testing.assert_allclose(c9.rhs(0, x, p), m9.rhs(0, x, p9), rtol=1e-13, atol=1e-12)
    x0[1] = 1.0
    assert not np.allclose(c9.rhs(0, x0, c9.param_vector(base)), m9.rhs(0, x0, p9))


def test_classical_constant_torque_at_zero_stroke_rate(c9, base):
    """eta_dot = 0, v_eps -> 0: T_CLM -> -r_p (mu N + F_s) sign(psi_dot) for any |psi_dot|."""
    x = _static(base)
    for v_eps, rel in ((1e-3, 2e-2), (1e-6, 2e-5), (1e-9, 2e-8)):
        p = c9.param_vector(base, v_eps=v_eps)
        for rate in (-3.0, -0.2, 0.2, 3.0):
            x[1] = rate
            T, N = _out(c9, x, p, "T_CLM"), _out(c9, x, p, "N_bearing")
            T_max = base["r_p"] * (base["mu"] * N + base["F_s"])
            assert T == pytest.approx(-math.copysign(T_max, rate), rel=rel)
    # and it is a continuous function of psi_dot through 0 (the regularization)
    p = c9.param_vector(base)
    x[1] = 0.0
    assert _out(c9, x, p, "T_CLM") == 0.0


@pytest.mark.parametrize("sigma", [0.0, 0.1, 0.5, 1.0, 3.0])
def test_sigma_dependence_matches_eq19(sigma, c9, base):
    """T_CLM / T_max from the compiled model (v_eps -> 0) equals eq. (19) over a cycle;
    the numpy mirror in analysis equals the model-side math twin."""
    p = c9.param_vector(base, v_eps=1e-10)
    th = np.linspace(0.0, 2 * np.pi, 181)
    th = th[np.abs(np.cos(th)) > 1e-3] if sigma == 0 else th  # square-wave jumps
    model_curve = ff.normalized_torque_model(c9, th, sigma, p)
    eq19 = ff.normalized_torque_eq19(th, sigma)
    np.testing.assert_allclose(model_curve, eq19, atol=1e-6)
    np.testing.assert_allclose(eq19, [sa.normalized_torque_eq19(t, sigma) for t in th],
                               atol=1e-15)
    if sigma > 0:  # the stroke rate lowers the peak: max = 1 / sqrt(1 + sigma^2)
        assert np.max(np.abs(model_curve)) == pytest.approx(1 / math.sqrt(1 + sigma**2),
                                                             rel=1e-6)


def test_compiled_friction_equals_sympy_expression(c9, base, rng):
    sym = get_model("coulomb9_contact")
    f = sp.lambdify([sym.states, sym.params], [sym.outputs["T_CLM"], sym.outputs["N_bearing"]],
                    "numpy")
    p = c9.param_vector(base)
    x0 = _static(base)
    for _ in range(20):
        x = x0 + np.array([0.05, 2, 0.005, 0.3, 0.002, 0.3, 0.005, 0.3, 0.02]) * rng.uniform(
            -1, 1, 9)
        T, N = f(x, p)
        assert _out(c9, x, p, "T_CLM") == pytest.approx(float(T), rel=1e-12)
        assert _out(c9, x, p, "N_bearing") == pytest.approx(float(N), rel=1e-12)


def test_bearing_normal_force_at_straight_rolling(c9, base):
    """Independent planar check of N (docs/ninth_order.md): Fz at C, two bearings."""
    ps = base.with_values(N_eps=1e-6)
    v = ps.values
    x = _static(ps)
    p = c9.param_vector(ps)
    beta, eta = x[4], x[6]
    th, phi = v["phi"] + beta, v["phi"]
    lg = _out(c9, x, p, "lg")
    e_eff = (v["e"] + v["R"] * math.sin(phi)) / math.cos(phi)
    # in W coordinates: C - B_L and Fz N.z
    rx, rz = -e_eff * math.cos(phi), -(lg - v["l_b"]) + e_eff * math.sin(phi)
    Fx, Fz_ = v["Fz"] * math.sin(th), v["Fz"] * math.cos(th)
    My = rz * Fx - rx * Fz_
    U = -My / (v["b0"] + eta)
    L = -Fx - U
    assert _out(c9, x, p, "N_bearing") == pytest.approx(abs(L) + abs(U), rel=1e-9)
    # a lateral tyre force adds to N
    x2 = x.copy()
    x2[8] = 0.02
    assert _out(c9, x2, p, "N_bearing") > _out(c9, x, p, "N_bearing")


def test_friction_subcases_4abc(c9, base):
    """Case 4a (F_s = 0), 4b (mu = 0.04), 4c (r_p = 0.035): the torque at one sliding state."""
    x = _static(base)
    x[1] = 1.0
    Ts, Ns = {}, {}
    for name in ("seed-table1", "seed-case4a", "seed-case4b", "seed-case4c"):
        ps = load_parameter_set(name)
        p = c9.param_vector(ps)
        Ts[name], Ns[name] = _out(c9, x, p, "T_CLM"), _out(c9, x, p, "N_bearing")
    N = Ns["seed-table1"]
    assert all(n == pytest.approx(N, rel=1e-12) for n in Ns.values())  # N is geometry/loads
    T0 = Ts["seed-table1"]
    assert Ts["seed-case4a"] / T0 == pytest.approx(0.08 * N / (0.08 * N + 5000), rel=1e-4)
    assert Ts["seed-case4b"] / T0 == pytest.approx((0.04 * N + 5000) / (0.08 * N + 5000),
                                                   rel=1e-4)
    # T = r_p (mu N + F_s) sign(psi_dot) once r_p psi_dot >> v_eps: linear in r_p
    assert Ts["seed-case4c"] / T0 == pytest.approx(0.5, rel=1e-3)


def _psi_history(model, p, x0, T):
    sol = solve_ivp(lambda t, x: model.rhs(t, x, p), (0, T[-1]), x0, method="Radau",
                    jac=lambda t, x: model.jac_x(x, p), rtol=1e-7, atol=1e-10, t_eval=T)
    assert sol.status == 0, sol.message
    return sol.y[0]


def test_results_converge_as_v_eps_shrinks(c9, base):
    """psi(t) over the sliding phase (0.3 s from psi(0) = 0.02 rad, until the torsion first
    sticks): the change per decade of v_eps shrinks ~10x (first order in v_eps) and the last
    one (1e-3 -> 1e-4 m/s) is below 0.5 % of the amplitude. (In a stuck phase the
    regularized torque lets psi creep with time constant ~ c_eq / k_psi, c_eq ~ 1 / v_eps:
    docs/ninth_order.md.)"""
    x0 = _static(base)
    x0[0] = 0.02
    T = np.linspace(0, 0.3, 151)
    runs = [_psi_history(c9, c9.param_vector(base, v_eps=v), x0, T) for v in (1e-2, 1e-3, 1e-4)]
    d1 = np.max(np.abs(runs[1] - runs[0]))
    d2 = np.max(np.abs(runs[2] - runs[1]))
    assert d2 < 0.2 * d1
    assert d2 < 0.005 * 0.02


def test_figure5_png(tmp_path, c9):
    for source in ("eq19", "model"):
        out = ff.plot_figure5(tmp_path / f"fig5_{source}.png", source=source,
                              model=c9 if source == "model" else None)
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="source"):
        ff.figure5_curves(source="nope")


def test_figure_module_does_not_import_sympy():
    code = ("import sys, nlgshimmy.analysis.figures.friction_figure as f; "
            "f.figure5_curves(source='eq19'); assert 'sympy' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
