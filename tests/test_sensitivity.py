"""Jacobian-based sensitivities equal finite differences (relative 1e-4): the eigenvalue
derivative from left/right vectors and f_xp, the equilibrium-shift term of the 9th-order
static stroke, and dFz_crit/dp by the implicit function theorem."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from nlgshimmy.analysis.linear.boundary import stability_boundary
from nlgshimmy.analysis.linear.equilibrium import equilibrium_shift, solve_equilibrium
from nlgshimmy.analysis.linear.sensitivity import (
    SensitivityResult,
    boundary_sensitivity,
    eigenvalue_gradient,
)
from nlgshimmy.cli import main
from nlgshimmy.model.parameters import ParameterError


def eigenvalue_at(m, p, target):
    x = solve_equilibrium(m, p)
    lam = np.linalg.eigvals(m.jac_x(x, p))
    return lam[np.argmin(np.abs(lam - target))]


def fd_gradient(m, p, target, rel=1e-6):
    """Central differences of the eigenvalue nearest ``target`` (equilibrium re-solved)."""
    out = np.zeros(len(p), complex)
    for k in range(len(p)):
        h = rel * max(abs(p[k]), 1e-3)
        up, dn = p.copy(), p.copy()
        up[k] += h
        dn[k] -= h
        out[k] = (eigenvalue_at(m, up, target) - eigenvalue_at(m, dn, target)) / (2 * h)
    return out


def assert_gradients_close(analytic, fd, p, rtol=1e-4):
    scaled_a, scaled_f = analytic * np.maximum(np.abs(p), 1e-3), fd * np.maximum(np.abs(p), 1e-3)
    scale = np.abs(scaled_f).max()  # per-parameter elasticity-like terms, relative to the largest
    np.testing.assert_allclose(scaled_a, scaled_f, rtol=rtol, atol=rtol * 1e-2 * scale)


@pytest.mark.parametrize("name,over", [("linear5", {"V": 30.0, "Fz": 6e4}),
                                       ("nonlinear5", {"V": 30.0, "Fz": 6e4}),
                                       ("somieski1997", {"V": 20.0, "k": -5.0})])
def test_eigenvalue_gradient_equals_finite_differences(compiled, name, over):
    m = compiled(name)
    p = m.param_vector(**over)
    lam, grad = eigenvalue_gradient(m, p)
    assert lam.imag > 0
    assert_gradients_close(grad, fd_gradient(m, p, lam), p)


def test_equilibrium_shift_term_of_the_static_stroke(compiled):
    """nonlinear9: x* moves with Fz, F0, eta_m, phi ...; d lambda/dp needs dJ/dx . dx*/dp."""
    m = compiled("nonlinear9")
    p = m.param_vector(V=30.0, Fz=6e4)
    x = solve_equilibrium(m, p)
    shift = equilibrium_shift(m, x, p)
    i = [m.param_names.index(n) for n in ("Fz", "F0", "eta_m", "phi", "n")]
    assert np.all(np.abs(shift[m.state_index("eta"), i]) > 1e-8)
    # dx*/dp against re-solved equilibria
    for k in i:
        h = 1e-6 * abs(p[k])
        up, dn = p.copy(), p.copy()
        up[k] += h
        dn[k] -= h
        fd = (solve_equilibrium(m, up) - solve_equilibrium(m, dn)) / (2 * h)
        np.testing.assert_allclose(shift[:, k], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
    for target in (None, "lateral"):
        lam, grad = eigenvalue_gradient(m, p)
        if target:  # the lateral pair (~17 Hz) as well as the critical one
            lam_all = np.linalg.eigvals(m.jac_x(x, p))
            lam, grad = eigenvalue_gradient(m, p, target=lam_all[np.argmin(np.abs(lam_all - 109j))])
        fd = fd_gradient(m, p, lam)
        assert_gradients_close(grad[i], fd[i], p[i])


@pytest.mark.parametrize("name,V", [("linear5", 20.0), ("linear5", 60.0), ("nonlinear5", 40.0)])
def test_critical_force_derivative_equals_finite_differences(compiled, name, V):
    m = compiled(name)
    p = m.param_vector(V=V)
    names = ["k_psi", "c_psi", "phi", "e", "Iz", "k_alpha", "c_lambda", "V"]
    res = boundary_sensitivity(m, [V], p=p, params_of_interest=names, rtol=1e-13)
    for j, n in enumerate(names):
        k = m.param_names.index(n)
        h = 1e-5 * abs(p[k])
        fz = []
        for s in (1, -1):
            q = p.copy()
            q[k] += s * h
            v = q[m.param_names.index("V")]
            fz.append(stability_boundary(m, [v], p=q, rtol=1e-13).critical()[0])
        fd = (fz[0] - fz[1]) / (2 * h)
        assert abs(res.derivative[0, j] / fd - 1) < 1e-4, n
    np.testing.assert_allclose(res.normalized, res.param_values * res.derivative / res.critical[:, None])


def test_ranking_table_and_round_trip(compiled, tmp_path):
    m = compiled("linear5")
    res = boundary_sensitivity(m, [20.0, 50.0, 80.0])
    # the swept V and the located Fz are operating conditions, not design parameters
    assert {"Fz", "V"}.isdisjoint(res.names) and len(res.names) == m.n_params - 2
    ranked = res.ranking()
    scores = [abs(r[1]) for r in ranked]
    assert scores == sorted(scores, reverse=True)
    assert {r[0] for r in ranked[:4]} >= {"c_psi", "k_alpha"}  # the big levers of linear5
    assert res.table().splitlines()[2].split()[1] == ranked[0][0]
    back = SensitivityResult.load(res.save(tmp_path))
    np.testing.assert_allclose(back.normalized, res.normalized)
    assert back.mode == res.mode and (tmp_path / "tornado.csv").exists()


def test_no_boundary_point_gives_nan_rows_and_bad_names_raise(compiled):
    m = compiled("linear5")
    res = boundary_sensitivity(m, [30.0], locate_range=(0.0, 1e3))
    assert np.isnan(res.critical[0]) and np.all(np.isnan(res.derivative)) and res.ranking() == []
    with pytest.raises(ParameterError, match="located parameter itself"):
        boundary_sensitivity(m, [30.0], params_of_interest=["Fz"])
    with pytest.raises(ParameterError, match="'foo' does not exist"):
        boundary_sensitivity(m, [30.0], params_of_interest=["foo"])


def test_cli_sensitivity(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sensitivity", "--model", "nonlinear5", "--range", "20:60:3",
                 "--params-of-interest", "k_psi,c_psi,phi,e", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rank" in text and "c_psi" in text
    with open(out / "sensitivity.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 4 and {r["parameter"] for r in rows} == {"k_psi", "c_psi", "phi", "e"}
    for f in ("tornado.png", "sensitivity_along.png"):
        assert (out / f).stat().st_size > 10_000


def test_swept_parameter_is_kept_in_the_data_but_not_ranked(compiled):
    m = compiled("linear5")
    res = boundary_sensitivity(m, [30.0, 40.0], params_of_interest=["V", "k_psi", "c_psi"])
    assert np.all(np.isfinite(res.derivative[:, 0]))  # dFz_crit/dV: the boundary's slope
    assert [r[0] for r in res.ranking()] == ["c_psi", "k_psi"]
    assert "(swept operating condition, not ranked)" in res.table()
    ax = res.plot_tornado()
    assert [t.get_text() for t in ax.get_yticklabels()] == ["k_psi", "c_psi"]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "p up: Fz_crit up", "p up: Fz_crit down", "min..max over V"]
    assert "operating conditions, not ranked" in ax.get_title()


def test_cli_sensitivity_without_crossing_says_so_and_writes_no_plots(tmp_path, capsys):
    import warnings

    out = tmp_path / "s"
    out.mkdir()
    (out / "tornado.png").write_bytes(b"stale")  # from an earlier run: must not survive
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. matplotlib's "no artists with labels"
        assert main(["sensitivity", "--model", "linear5", "--values", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "no crossing in range: no Fz_crit in [0, 200000] for any value of V" in text
    assert not (out / "tornado.png").exists() and not (out / "sensitivity_along.png").exists()
    with open(out / "tornado.csv") as fh:
        assert [r["parameter"] for r in csv.DictReader(fh)] == ["no crossing in range"]
    with open(out / "sensitivity.csv") as fh:
        assert {r["mode"] for r in csv.DictReader(fh)} == {"stable in range"}


def test_partial_crossings_are_listed_and_empty_plots_say_why(compiled):
    m = compiled("linear5")
    res = boundary_sensitivity(m, [2.0, 30.0])
    assert res.ranking() and "no crossing in range" in res.table() and "V = 2 " in res.table()
    none = boundary_sensitivity(m, [2.0])
    for ax in (none.plot_tornado(), none.plot_along()):
        assert any("no crossing in range" in t.get_text() for t in ax.texts)
