"""Limit cycles by collocation: closed forms of normal forms, time integration, failures."""

from __future__ import annotations

import numpy as np
import pytest

from nlgshimmy.analysis.bifurcation.cycle_result import CycleBranch
from nlgshimmy.analysis.bifurcation.cycles import (
    CycleError,
    CycleProblem,
    CycleSettings,
    continue_cycles,
    cycle_at,
    cycle_branch,
    start_from_simulation,
)
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate


@pytest.mark.parametrize("c3", [-1.0, 1.0])
def test_stuart_landau_cycles_match_closed_forms(normal_forms, c3):
    """Radius sqrt(-mu/c3), period 2 pi / (omega + b3 r^2), multiplier exp(-2 mu T)."""
    m = normal_forms("stuart_landau")
    omega, b3 = 2.0, 0.5
    p = m.param_vector(mu=0.0, omega=omega, c3=c3, b3=b3)
    settings = CycleSettings(ntst=20, max_steps=40, h_max=0.3)
    br = cycle_branch(m, p, "mu", start="hopf", lower=-0.5, upper=0.5, settings=settings)
    assert br.status in ("bounds", "max_steps") and len(br) > 20
    mu = br.parameter
    assert np.all(mu * c3 < 0)  # supercritical: mu > 0; subcritical: mu < 0
    r = np.sqrt(-mu / c3)
    assert np.allclose(br.amplitude("x"), r, rtol=1e-5, atol=1e-9)  # interpolant between nodes
    T = 2 * np.pi / (omega + b3 * r**2)
    assert np.allclose(br.period, T, rtol=1e-7)
    assert np.max(br.trivial_error) < 1e-6
    assert np.allclose(br.multipliers[:, 1].real, np.exp(-2 * mu * T), rtol=1e-6)
    assert np.all(br.stable == (c3 < 0))
    assert br.special[0].kind == "hopf" and abs(br.special[0].parameter) < 1e-10


def test_a_branch_leaving_its_range_names_the_parameter(normal_forms):
    """The status message says which quantity left the box (it read 'component 1001 = 8.33')."""
    m = normal_forms("stuart_landau")
    p = m.param_vector(mu=0.0, omega=2.0, c3=-1.0, b3=0.5)
    br = cycle_branch(m, p, "mu", start="hopf", lower=-0.5, upper=0.05,
                      settings=CycleSettings(ntst=20, max_steps=60, h_max=0.3))
    assert br.status == "bounds"
    assert "the free parameter mu" in br.message and "component" not in br.message


def test_bautin_fold_of_cycles(normal_forms):
    """Subcritical Hopf (c3 > 0, c5 < 0): the branch folds at mu = c3^2 / (4 c5), r^2 =
    -c3 / (2 c5), and turns stable there."""
    m = normal_forms("bautin")
    c3, c5 = 0.2, -1.0
    p = m.param_vector(mu=0.0, omega=1.0, c3=c3, c5=c5)
    br = cycle_branch(m, p, "mu", start="hopf", lower=-0.5, upper=0.5,
                      settings=CycleSettings(ntst=20, max_steps=60, h_max=0.3))
    folds = [s for s in br.special if s.kind == "LPC"]
    assert len(folds) == 1 and folds[0].located
    assert folds[0].parameter == pytest.approx(c3**2 / (4 * c5), rel=1e-7)
    assert folds[0].amplitudes[0] == pytest.approx(np.sqrt(-c3 / (2 * c5)), rel=1e-5)
    i = folds[0].index
    assert not br.stable[max(i - 1, 0)] and br.stable[i + 2]


def _distinct_maxima(x: np.ndarray, rel: float = 1e-3) -> int:
    """Number of distinct local-maximum values of a sampled signal (within rel of its range)."""
    peaks = np.sort(x[1:-1][(x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:])])
    return 1 + int(np.sum(np.diff(peaks) > rel * np.ptp(x)))


def test_roessler_period_doubling_is_located_and_is_one(normal_forms):
    """Roessler (a = b = 0.2) from its simulated period-1 cycle at c = 2.5: one PD point, with
    a Floquet multiplier at -1, near the c ~ 2.83 of the literature. Independently, by time
    integration: just below it the maxima of x alternate around the cycle's and their
    differences shrink by the branch's multiplier per period; well below it one distinct
    maximum remains, above it two (the doubled cycle)."""
    m = normal_forms("roessler")
    p = m.param_vector(ra=0.2, rb=0.2, rc=2.5)
    problem = CycleProblem(m, p, "rc", CycleSettings(ntst=40, max_steps=60, h_max=0.2))
    u0, _ = start_from_simulation(problem, t_end=300.0, window=20.0)
    br = continue_cycles(problem, u0, 1.0, 2.0, 3.3)
    pd = [s for s in br.special if s.kind == "PD"]
    assert len(pd) == 1 and pd[0].located and 2.80 < pd[0].parameter < 2.86
    assert min(abs(np.asarray(pd[0].multipliers) + 1)) < 1e-6
    assert br.stable[0] and not br.stable[-1]
    c_pd = pd[0].parameter
    k = int(np.flatnonzero(br.parameter < c_pd)[-1])  # the last branch point before it
    mu = br.multipliers[k][np.argmin(abs(br.multipliers[k] + 1))].real
    r = simulate(m, m.param_vector(ra=0.2, rb=0.2, rc=br.parameter[k]),
                 SimulationOptions(t_end=300.0, window=250.0, reltol=1e-11, abstol=1e-13))
    _, xe = r.extrema["psi"]  # refined on the dense output
    maxima = xe[xe > np.mean(xe)]
    d = -np.diff(maxima)
    assert np.median(d[1:] / d[:-1]) == pytest.approx(mu, rel=1e-2)
    opts = SimulationOptions(t_end=600.0, window=60.0, reltol=1e-10, abstol=1e-12, sample_rate=200.0)
    for c, expect in [(c_pd - 0.3, 1), (c_pd + 0.08, 2)]:
        r = simulate(m, m.param_vector(ra=0.2, rb=0.2, rc=c), opts)
        assert r.status == "ok"
        assert _distinct_maxima(r.x[0][r.window_mask()]) == expect, c


def test_a_decaying_oscillation_gives_no_cycle_start(compiled):
    """nonlinear5 at 0.97 x its supercritical torsional Hopf velocity (Fz = 100 kN): a run
    still swings after 4 s, but no cycle exists there, and Newton lands on the equilibrium."""
    m = compiled("nonlinear5")
    p = m.param_vector(Fz=1e5, V=0.97 * 8.0173)
    pr = CycleProblem(m, p, "V")
    with pytest.raises(CycleError, match="corrected onto the equilibrium"):
        start_from_simulation(pr, t_end=4.0)


def test_floquet_multipliers_match_variational_monodromy(compiled):
    """nonlinear5: condensation multipliers vs a central-difference monodromy of CVODES."""
    import casadi as ca

    m = compiled("nonlinear5")
    p = m.param_vector(Fz=1e5, V=20.0)
    pr = CycleProblem(m, p, "V")
    u, _ = start_from_simulation(pr, t_end=20.0)
    T = pr.period(u)
    x0 = pr.system.states(u)[0, 0]
    F = ca.integrator("flow", "cvodes", m.casadi_function("dae"), 0.0, T,
                      {"reltol": 1e-12, "abstol": 1e-14})
    step = 1e-6 * np.maximum(np.abs(pr.amplitudes(u)), 1e-6)
    M = np.column_stack([
        (np.asarray(F(x0=x0 + step[k] * e, p=p)["xf"]).ravel()
         - np.asarray(F(x0=x0 - step[k] * e, p=p)["xf"]).ravel()) / (2 * step[k])
        for k, e in enumerate(np.eye(m.n_states))])
    ref = np.sort_complex(np.linalg.eigvals(M))
    mu = pr.multipliers(u)
    assert abs(mu[0] - 1) < 1e-6
    big = ref[np.abs(ref) > 1e-2]
    for z in big:
        assert np.min(np.abs(mu - z)) < 1e-4 * max(1.0, abs(z))


def test_nonlinear5_cycle_matches_settled_time_integration(compiled):
    """Stable torsional cycles of the branch from the Hopf point vs 60 s runs (1 %)."""
    m = compiled("nonlinear5")
    p = m.param_vector(Fz=1e5, V=8.0)
    br = cycle_branch(m, p, "V", start="hopf", lower=1.0, upper=100.0)
    assert br.status == "hopf" and [s.kind for s in br.special].count("hopf") == 2
    assert br.stable.any()
    pr = CycleProblem(m, p, "V")  # cycle_at moves it onto the point's mesh
    for V in (15.0, 25.0):
        u = cycle_at(pr, br, V, stable_only=True)
        assert pr.multipliers(u)[1:].__abs__().max() < 1
        run = simulate(m, m.param_vector(Fz=1e5, V=V), SimulationOptions(t_end=60.0, window=2.0))
        assert run.status == "ok"
        x = run.x[:, run.window_mask()]
        for k in (m.state_index("psi"), m.state_index("delta")):
            assert pr.amplitudes(u)[k] == pytest.approx(0.5 * np.ptp(x[k]), rel=0.01)


def test_failed_continuation_reports_last_good_point(normal_forms):
    """A branch whose corrector stops converging past mu = 0.3 (the residual is made
    non-finite there) ends 'step_too_small' with its last good cycle just before 0.3."""
    from nlgshimmy.analysis.bifurcation.cycles import continue_cycles, nearest_hopf, start_at_hopf

    class Broken(CycleProblem):
        def residual(self, u):
            return super().residual(u) * (np.nan if u[-1] > 0.3 else 1.0)

    m = normal_forms("stuart_landau")
    p = m.param_vector(mu=0.0, omega=1.0, c3=-1.0, b3=0.0)
    pr = Broken(m, p, "mu", CycleSettings(ntst=8, max_steps=60, h_min=1e-3))
    u0 = start_at_hopf(pr, nearest_hopf(m, p, "mu"))
    br = continue_cycles(pr, u0, upper=1.0, state_scale=np.array([0.1, 0.1]))
    assert br.failed and br.status == "step_too_small"
    assert "not finite" in br.message
    good = br.last_good
    assert 0.25 < good["mu"] <= 0.3 and len(br) > 5
    assert good["x"] == pytest.approx(np.sqrt(good["mu"]), rel=1e-4)  # a true cycle
    assert np.all(np.isfinite(br.amplitudes)) and np.all(np.isfinite(br.period))


def test_branch_save_load_round_trip(normal_forms, tmp_path):
    m = normal_forms("bautin")
    p = m.param_vector(mu=0.0, omega=1.0, c3=0.2, c5=-1.0)
    br = cycle_branch(m, p, "mu", start="hopf", lower=-0.5, upper=0.5,
                      settings=CycleSettings(ntst=10, max_steps=15))
    back = CycleBranch.load(br.save(tmp_path / "b.nc"))
    assert back.model_hash == m.hash and back.params["c3"] == 0.2
    assert np.array_equal(back.multipliers, br.multipliers)
    assert [s.kind for s in back.special] == [s.kind for s in br.special]
    assert back.status == br.status


def test_bautin_fold_curve_emanates_from_the_gh_point(normal_forms, tmp_path):
    """The LPC curve in (mu, c3) is mu = c3^2 / (4 c5): it leaves the GH point (0, 0)
    tangent to the Hopf line mu = 0."""
    from nlgshimmy.analysis.bifurcation.cycle_folds import FoldCurve, fold_curve

    m = normal_forms("bautin")
    c5 = -1.0
    p = m.param_vector(mu=0.0, omega=1.0, c3=0.2, c5=c5)
    br = cycle_branch(m, p, "mu", start="hopf", lower=-0.5, upper=0.5,
                      settings=CycleSettings(ntst=12, max_steps=40, h_max=0.3))
    lpc = next(s for s in br.special if s.kind == "LPC")
    fc = fold_curve(m, br, lpc, "c3", (0.02, 0.6))
    assert fc.status == ("bounds", "bounds") and len(fc) > 10
    c3 = fc.second_values
    assert np.allclose(fc.first_values, c3**2 / (4 * c5), rtol=1e-6, atol=1e-9)
    assert np.allclose(fc.amplitudes[:, 0], np.sqrt(-c3 / (2 * c5)), rtol=1e-4)
    assert c3.min() == pytest.approx(0.02) and c3.max() == pytest.approx(0.6)
    coef = np.polyfit(c3, fc.first_values, 2)  # mu(0) = 0 and dmu/dc3(0) = 0: the GH point
    assert abs(coef[2]) < 1e-8 and abs(coef[1]) < 1e-7
    assert fc.max_mesh_error <= CycleSettings().mesh_tol and set(fc.ntst) == {12}
    back = FoldCurve.load(fc.save(tmp_path / "fold.csv"))
    assert np.allclose(back.first_values, fc.first_values) and back.status == fc.status
    np.testing.assert_allclose(back.mesh_error, fc.mesh_error, rtol=1e-10)
    np.testing.assert_array_equal(back.ntst, fc.ntst)
    back.plot(tmp_path / "fold.png")
    assert (tmp_path / "fold.png").stat().st_size > 0


def test_hopf_pair_of_the_airframe_loaded_gear_is_the_shimmy_pair(compiled):
    """The undamped axial/heave pairs of the 11-state gear sit closer to the axis than the
    shimmy pair near its Hopf point; the default start must still refine the lateral onset
    (V = 50 m/s: 85.20 kN, docs/bifurcation.md), not stall on an undamped mode."""
    from nlgshimmy.analysis.bifurcation.cycles import nearest_hopf

    m = compiled("coulomb9")
    for fz in (8.3e4, 8.52e4, 8.7e4):  # below, at and above the onset
        hopf = nearest_hopf(m, m.param_vector(V=50.0, Fz=fz), "Fz")
        assert hopf.mode == "lateral"
        assert hopf.value("Fz") == pytest.approx(85200.86, rel=1e-5)


def test_a_stability_change_without_a_special_point_is_located_within_the_step(compiled):
    """k_lambda = 3 at 200 kN: the large torsional cycle, stable at 29.82 m/s (time
    integration settles on psi 1.4025 rad there, and on 1.4066 rad at 29.5 m/s), loses
    stability towards lower V at a branch point of cycles (a real multiplier through +1,
    no fold; near it the multipliers cannot tell) that one step passes (29.82 -> 27.02 m/s).
    The step is bisected and the branch holds the last certainly stable cycle found, at
    29.47 m/s: without it the whole step counted as not stable."""
    from nlgshimmy.analysis.bifurcation.settled_runs import LIMITS
    from nlgshimmy.model.parameters import load_parameter_set

    m = compiled("nonlinear5")
    p = m.param_vector(load_parameter_set("seed-table1-klambda3"))
    p[m.param_names.index("Fz")], p[m.param_names.index("V")] = 2e5, 29.82
    pr = CycleProblem(m, p, "V", CycleSettings(ntst=30, h0=0.1, h_max=0.4, max_steps=1))
    u0, _ = start_from_simulation(pr, t_end=60.0, psi0=0.95, limits=LIMITS)
    assert pr.amplitudes(u0)[m.state_names.index("psi")] == pytest.approx(1.4025, abs=2e-3)
    br = continue_cycles(pr, u0, -1.0, 0.5, 100.0)
    V, st = br.parameter, br.n_unstable == 0
    assert len(br) == 3 and list(st) == [True, True, False]
    assert V[0] - V[1] >= (V[0] - V[2]) / 16 and V[1] > V[2]
    psi = br.amplitudes[:, m.state_names.index("psi")]
    assert psi[1] == pytest.approx(1.4068, abs=2e-3)  # time integration at 29.5 m/s: 1.4066


def test_cycles_check_overlays_runs_started_on_the_cycles(tmp_path, capsys):
    """``cycles --check N`` runs time integrations at N stable cycles (those whose slowest other
    multiplier decays within the run; the gear's lightly damped modes have |mu| ~0.99 per
    period, so a fixed bound on |mu| left none) from a point of each cycle, and their settled
    amplitudes match the branch's."""
    import re

    from nlgshimmy.cli import main

    assert main(["cycles", "--model", "nonlinear5", "--at", "8", "--set", "Fz=1e5", "--range", "1:100",
                 "--check", "2", "--no-progress", "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    got = re.search(r"time integration \(60 s\) at (\d+) stable cycles: psi amplitudes differ by at most "
                    r"([\d.]+) %", out)
    assert got, out
    assert int(got.group(1)) == 2 and float(got.group(2)) < 0.5


@pytest.mark.parametrize("name", ["nonlinear5", "coulomb9"])
def test_condensed_bordered_solve_equals_the_sparse_lu(compiled, name):
    """The collocation Jacobian's bordered system solved by condensation (every interval's
    Gauss-point unknowns eliminated, then the cyclic system of the mesh points) gives the
    sparse LU's solution on a non-uniform mesh with scaled columns, with the matrix and its
    transpose, with two globals and with three (a fold's extended system); a matrix of
    another pattern falls back to the sparse LU."""
    from scipy import sparse

    from nlgshimmy.analysis.bifurcation import continuation as cont
    from nlgshimmy.analysis.bifurcation.collocation import CollocationSystem

    m = compiled(name)
    rng = np.random.default_rng(3)
    mesh = np.sort(np.r_[0.0, rng.uniform(0.02, 0.98, 11), 1.0])
    sysm = CollocationSystem(m, m.n_states, mesh, 4, m.param_names.index("V"))
    p = m.param_vector(V=40.0, Fz=1e5)
    # near the static equilibrium (coulomb9: far off it the stroke or the tyre leave their range)
    X = m.equilibrium_guess(p) + 1e-4 * rng.standard_normal((sysm.ntst, 5, m.n_states))
    u = sysm.pack(X, 0.06, 40.0)
    s = np.exp(rng.uniform(-3, 3, sysm.size))
    J = cont._scale_columns(sysm.jacobian(u, p, u), s)
    row, rhs = rng.standard_normal(sysm.size), rng.standard_normal(sysm.size)
    from nlgshimmy.analysis.bifurcation import condensation

    ref = cont.sparse_bordered_solve(J, row, rhs)
    before = dict(condensation.CONDENSATION_FALLBACKS)
    z = sysm.bordered_solve(J, row, rhs)
    assert condensation.CONDENSATION_FALLBACKS == before  # condensed, not the sparse LU
    assert np.max(np.abs(z - ref)) <= 1e-9 * np.max(np.abs(ref))
    M = sparse.vstack([J, sparse.csr_matrix(row[None, :])])
    assert np.max(np.abs(M @ z - rhs)) <= 1e-9 * np.max(np.abs(rhs))
    # the transposed system, and one more global column and dense row (a fold's system)
    def close(z, A, b):  # as the sparse LU's solution (both to rounding of a scaled system)
        ref = cont.sparse_solve(A, b)
        assert np.max(np.abs(z - ref)) <= 1e-8 * np.max(np.abs(ref))

    close(sysm.bordered_solve(J, row, rhs, trans=True), M.T, rhs)
    J3 = sparse.bmat([[J, rng.standard_normal((J.shape[0], 1))],
                      [rng.standard_normal((1, sysm.size)), rng.standard_normal((1, 1))]],
                     format="csr")
    row3, rhs3 = rng.standard_normal(sysm.size + 1), rng.standard_normal(sysm.size + 1)
    M3 = sparse.vstack([J3, sparse.csr_matrix(row3[None, :])])
    for trans in (False, True):
        close(sysm.bordered_solve(J3, row3, rhs3, trans=trans), M3.T if trans else M3, rhs3)
    assert condensation.CONDENSATION_FALLBACKS == before
    # a coupling outside the collocation pattern (interval 0 to interval 2): the sparse LU
    J2 = J.tolil()
    J2[0, 2 * 5 * m.n_states + 7] = 0.5
    J2 = J2.tocsr()
    ref2 = cont.sparse_bordered_solve(J2, row, rhs)
    np.testing.assert_array_equal(sysm.bordered_solve(J2, row, rhs), ref2)
    key = "not the collocation pattern"
    assert condensation.CONDENSATION_FALLBACKS[key] == before.get(key, 0) + 1
