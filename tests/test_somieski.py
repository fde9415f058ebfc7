"""Somieski (1997) 3rd-order model: equations, published parameters, and the numerical
boundary against the Routh-Hurwitz condition derived here in sympy (not a copied number)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import sympy as sp

from nlgshimmy.analysis.linear.boundary import STABLE, stability_boundary
from nlgshimmy.cli import main
from nlgshimmy.model import get_model
from nlgshimmy.model.parameters import load_parameter_set

PUBLISHED = dict(a=0.1, e=0.1, Iz=1.0, Fz=9000.0, c=-1e5, cF_alpha=20.0, cM_alpha=-2.0,
                 kappa=-270.0, sigma=0.3)


@pytest.fixture(scope="module")
def hurwitz():
    """(V symbol, symbols by name, Hurwitz conditions) of the model's characteristic polynomial."""
    model = get_model("somieski1997")
    sym = {s.name: s for s in model.params}
    A = model.forcing.jacobian(sp.Matrix(model.states))
    s = sp.Symbol("s")
    a3, a2, a1, a0 = sp.Poly((s * sp.eye(3) - A).det(), s).all_coeffs()
    assert a3 == 1
    # third order: stable iff a2 > 0, a0 > 0 and a2 a1 - a0 > 0 (Routh-Hurwitz)
    return sym, (a2, a0, sp.together(a2 * a1 - a0))


def analytic_critical_speeds(hurwitz, **values):
    """Positive V where the Hurwitz determinant a2 a1 - a0 changes sign (a2, a0 > 0)."""
    sym, (a2, a0, H) = hurwitz
    subs = {sym[k]: v for k, v in {**PUBLISHED, **values}.items()}
    V = sym["V"]
    num = sp.Poly(sp.numer(H.subs(subs)), V)
    roots = [complex(r) for r in num.nroots(n=30)]
    speeds = sorted(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0)
    for v in speeds:  # the other two conditions hold there: the crossing is a Hopf pair
        assert float(a2.subs(subs).subs(V, v)) > 0 and float(a0.subs(subs).subs(V, v)) > 0
    return speeds


def test_published_parameter_set():
    pset = load_parameter_set("somieski1997")
    assert pset.family == "somieski"
    for k, v in PUBLISHED.items():
        assert pset[k] == v
    assert -50.0 <= pset["k"] <= 0.0


def test_equations_are_the_stated_physics():
    m = get_model("somieski1997")
    s = {x.name: x for x in (*m.states, *m.params)}
    psi, psi_dot, y = s["psi"], s["psi_dot"], s["y"]
    alpha = y / s["sigma"]
    moment = (s["c"] * psi + s["k"] * psi_dot + s["cM_alpha"] * s["Fz"] * alpha
              - s["e"] * s["cF_alpha"] * s["Fz"] * alpha + s["kappa"] / s["V"] * psi_dot)
    y_rate = s["V"] * psi + (s["e"] - s["a"]) * psi_dot - s["V"] * alpha
    expected = sp.Matrix([psi_dot, moment / s["Iz"], y_rate])
    assert sp.simplify(m.rhs() - expected) == sp.zeros(3, 1)


@pytest.mark.parametrize("Fz", [5000.0, 9000.0, 15000.0])
def test_zero_damping_boundary_matches_routh_hurwitz(compiled, hurwitz, Fz):
    m = compiled("somieski1997")
    (v_crit,) = analytic_critical_speeds(hurwitz, k=0.0, Fz=Fz)
    res = stability_boundary(m, [Fz], along="Fz", locate="V", p=m.param_vector(k=0.0))
    assert len(res.crossings) == 1
    c = res.crossings[0]
    assert c.direction == 1 and c.mode == "torsional"
    assert abs(c.value - v_crit) <= 1e-6 * v_crit


def test_damping_moves_and_closes_the_unstable_speed_range(compiled, hurwitz):
    m = compiled("somieski1997")
    k25 = analytic_critical_speeds(hurwitz, k=-25.0)  # unstable between two speeds
    res = stability_boundary(m, [-25.0], along="k", locate="V", locate_range=(0.5, 400.0),
                             n_bracket=201)
    assert len(k25) == 2 and [c.direction for c in res.crossings] == [1, -1]
    np.testing.assert_allclose([c.value for c in res.crossings], k25, rtol=1e-6)
    assert k25[0] > analytic_critical_speeds(hurwitz, k=-10.0)[0]  # more damping, later onset
    assert analytic_critical_speeds(hurwitz, k=-50.0) == []  # enough damping: no real root
    res = stability_boundary(m, [-50.0], along="k", locate="V", locate_range=(0.5, 80.0))
    assert res.crossings == [] and res.status == [STABLE]


def test_cli_critical_speed_example(tmp_path, hurwitz):
    out = tmp_path / "som"
    assert main(["boundary", "--model", "somieski1997", "--along", "Fz", "--locate", "V",
                 "--values", "9000", "--set", "k=0", "--out", str(out)]) == 0
    with open(out / "boundary.csv") as fh:
        (row,) = list(csv.DictReader(fh))
    (v_crit,) = analytic_critical_speeds(hurwitz, k=0.0)
    assert abs(float(row["V_crit"]) / v_crit - 1) < 1e-6 and row["mode"] == "torsional"
