"""Time integration against independent references: eigenvalues, scipy, tolerances."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, StateLimits, initial_state, simulate
from nlgshimmy.cli import main


def _critical_eigenvalue(model, p):
    ev = np.linalg.eigvals(model.jac_x(initial_state(model, p, 0.0), p))
    return ev[np.argmax(ev.real)]


@pytest.mark.parametrize("fz", [5.0e4, 7.0e4])  # just below / above the linear boundary at 40 m/s
def test_small_amplitude_growth_rate_equals_critical_eigenvalue(compiled, fz):
    m = compiled("nonlinear5")
    p = m.param_vector(V=40.0, Fz=fz)
    lam = _critical_eigenvalue(m, p)
    assert abs(lam.real) < 0.2  # near the boundary: slow growth or decay
    # small start (linear regime); the other modes (Re <= -0.5 /s) have decayed by t = 20 s
    r = simulate(m, p, SimulationOptions(t_end=45.0, window=25.0, psi0=1e-4, reltol=1e-9, abstol=1e-13))
    metrics = r.metrics()
    assert metrics.growth_rate == pytest.approx(lam.real, rel=1e-3)  # measured 2e-5..5e-5
    assert metrics.frequency == pytest.approx(lam.imag / (2 * np.pi), rel=1e-4)


def test_well_inside_the_stable_region_decays(compiled):
    m = compiled("nonlinear5")
    r = simulate(m, m.param_vector(V=40.0, Fz=2.0e4), SimulationOptions(t_end=10.0, window=2.0))
    metrics = r.metrics()
    assert r.status == "ok" and metrics.classification == "stable"
    assert metrics.psi_amp < 1e-3 * 0.02 and metrics.growth_rate < 0


def test_limit_cycle_amplitude_converged_under_tighter_tolerances(compiled):
    m = compiled("nonlinear5")
    p = m.param_vector(V=50.0, Fz=1.5e5)
    base = simulate(m, p).metrics()
    tight = simulate(m, p, SimulationOptions(reltol=1e-9, abstol=1e-12, method="bdf")).metrics()
    assert base.classification == tight.classification == "rotational-dominant"
    assert base.psi_amp > 0.05  # a real limit cycle, far above psi(0) = 0.02 rad
    assert base.psi_amp == pytest.approx(tight.psi_amp, rel=1e-3)
    assert base.delta_amp == pytest.approx(tight.delta_amp, rel=1e-3)
    assert abs(tight.growth_rate) < 0.01  # saturated: neither growing nor decaying


def test_cvodes_matches_scipy_radau_on_the_compiled_rhs(compiled):
    m = compiled("nonlinear5")
    p = m.param_vector(V=30.0, Fz=1.2e5)
    opts = SimulationOptions(t_end=2.0, window=1.0, record="full", reltol=1e-10, abstol=1e-12)
    r = simulate(m, p, opts)
    ref = solve_ivp(lambda t, x: m.rhs(t, x, p), (0, 2.0), r.x[:, 0], method="Radau", t_eval=r.t,
                    jac=lambda t, x: m.jac_x(x, p), rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(ref.y - r.x) / (np.max(np.abs(r.x), axis=1, keepdims=True))) < 1e-6


def test_coulomb_torque_does_not_raise_rotational_amplitude(compiled):
    case3, case4 = compiled("nonlinear9"), compiled("coulomb9")
    point = {"V": 50.0, "Fz": 1.5e5}  # rotational-dominant in Case 3 (point B)
    a3 = simulate(case3, case3.param_vector(**point)).metrics()
    a4 = simulate(case4, case4.param_vector(**point)).metrics()
    assert a3.classification == "rotational-dominant"
    assert a4.psi_amp <= a3.psi_amp


def test_ninth_order_static_start_is_the_static_stroke_paper_start_the_extended_strut(compiled):
    m = compiled("nonlinear9")
    p = m.param_vector(V=40.0, Fz=5e4)
    x0 = initial_state(m, p, 0.02, "static")
    assert 0.3 < x0[m.state_index("eta")] < 0.6
    assert np.max(np.abs(m.rhs(0, initial_state(m, p, 0.0, "static"), p))) < 1e-8
    x0 = initial_state(m, p, 0.02)  # the default: the paper's start
    eta = x0[m.state_index("eta")]
    assert -1e-3 < eta <= 0.0 and x0[m.state_index("psi")] == 0.02
    y = m.output_dict(x0, p)
    assert y["F_topout"] == pytest.approx(y["F_gas"], rel=1e-9)  # resting on the stop
    assert abs(y["tyre_deflection"]) < 1e-12 and y["F_tyre"] == 0.0  # tyre touching, unloaded


@pytest.mark.parametrize("integrator, too_much_work", [("cvodes", "CV_TOO_MUCH_WORK"),
                                                      ("generated", "step limit of 600 attempted steps")])
def test_state_limit_and_failure_end_with_a_status_not_nan(compiled, integrator, too_much_work):
    m = compiled("nonlinear5")
    p = m.param_vector(V=50.0, Fz=1.5e5)
    tight = SimulationOptions(t_end=30.0, limits=StateLimits(state_abs_max={"psi": 0.05}),
                              integrator=integrator)
    r = simulate(m, p, tight)
    assert r.status == "state-limit" and "psi" in r.message and r.t_stop < 30.0
    assert np.all(np.isfinite(r.x))
    assert r.metrics().classification == "diverged"
    # max_steps exhausted: CVODES per output interval, the generated routine per 5 s segment
    r = simulate(m, p, SimulationOptions(t_end=30.0, window=1.0, monitor_rate=0.25, max_steps=100,
                                         integrator=integrator))
    assert r.status == "failed" and too_much_work in r.message and r.t_stop < 30.0


@pytest.mark.parametrize("kw, name", [({"window": 40.0}, "window"), ({"t_end": 0.0}, "t_end"),
                                      ({"t_end": 2.0, "window": 2.0}, r"window = 2.0 .* \(0, t_end=2\) s"),
                                      ({"t_end": 2.0, "window": 0.0}, r"window = 0.0 .* \(0, t_end=2\) s"),
                                      ({"method": "rk4"}, "method"), ({"reltol": 2.0}, "reltol")])
def test_bad_simulation_options(kw, name):
    with pytest.raises(ValueError, match=name):
        SimulationOptions(**kw)


def test_simulate_command_writes_history_plot_and_metrics(tmp_path, capsys):
    rc = main(["simulate", "--model", "nonlinear5", "--velocity", "50", "--fz", "1.5e5",
               "--t-end", "3", "--window", "1", "--out", str(tmp_path)])
    assert rc == 0
    table = np.loadtxt(tmp_path / "history.csv", delimiter=",", skiprows=1)
    assert table.shape[0] == 3001 and table[-1, 0] == pytest.approx(3.0)
    header = (tmp_path / "history.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["time [s]", "psi [rad]", "psi_dot [rad/s]"] and "lg [m]" in header
    assert (tmp_path / "history.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "metrics.json").read_text(), parse_constant=_no_nan)
    assert summary["status"] == "ok" and summary["psi_amp"] > 0 and summary["beta_amp"] is None
    assert main(["simulate", "--model", "nonlinear5", "--velocity", "0", "--fz", "1e5",
                 "--out", str(tmp_path)]) == 2
    assert "'V'" in capsys.readouterr().err


def test_no_static_equilibrium_is_a_failed_run_not_an_exception(compiled, monkeypatch):
    from nlgshimmy.analysis.linear import equilibrium

    m = compiled("nonlinear9")

    def no_solution(model, p, **kw):
        raise equilibrium.EquilibriumError("Newton did not converge (test)")

    monkeypatch.setattr(equilibrium, "solve_equilibrium", no_solution)
    r = simulate(m, m.param_vector(V=40.0, Fz=5e4), SimulationOptions(start="static"))
    assert r.status == "failed" and "no static equilibrium" in r.message
    assert r.metrics().classification == "failed"


@pytest.mark.parametrize("window", ["5", "2", "0", "-1"])
def test_window_not_inside_t_end_is_a_clear_error(tmp_path, capsys, window):
    rc = main(["simulate", "--model", "nonlinear5", "--velocity", "50", "--fz", "1.5e5", "--t-end", "2",
               "--window", window, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and f"--window {float(window):g} s is outside its valid range (0, t_end=2) s" in err
    assert not (tmp_path / "history.csv").exists()


def test_default_window_is_5s_or_a_third_of_a_short_t_end(capsys):
    from nlgshimmy.commands.nonlinear import metrics_window

    assert metrics_window(30.0, None) == 5.0 and capsys.readouterr().err == ""
    assert metrics_window(2.0, None) == pytest.approx(2.0 / 3)
    assert "using --window 0.6667 s (t_end/3)" in capsys.readouterr().err
    assert metrics_window(30.0, 10.0) == 10.0


@pytest.mark.parametrize("command", ["simulate", "map"])
def test_unwritable_output_folder_is_a_clear_error(tmp_path, capsys, command):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    point = (["--velocity", "50", "--fz", "1.5e5"] if command == "simulate"
             else ["--v-range", "20:40:2", "--fz-range", "2e4:4e4:2", "--no-progress"])
    rc = main([command, "--model", "nonlinear5", *point, "--out", str(blocker / "sub")])
    assert rc == 2 and f"--out {blocker / 'sub'}: cannot write to this folder" in capsys.readouterr().err


def test_failed_simulate_exits_1_with_its_message_and_no_empty_plot(tmp_path, capsys):
    (tmp_path / "history.png").write_bytes(b"an older run's plot")
    rc = main(["simulate", "--model", "nonlinear9", "--velocity", "40", "--fz", "1e6", "--set", "F0=0.1",
               "--set", "n=0.5", "--t-end", "3", "--window", "1", "--start", "static",
               "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert rc == 1 and "run failed at t = 0 s: no static equilibrium" in captured.err
    assert "failed" in captured.out and not (tmp_path / "history.png").exists()
    assert (tmp_path / "history.csv").exists()
    summary = json.loads((tmp_path / "metrics.json").read_text(), parse_constant=_no_nan)
    assert summary["status"] == "failed" and summary["psi_amp"] is None  # NaN is written as null


def _no_nan(name):
    raise AssertionError(f"metrics.json holds {name}, which is not JSON")


@pytest.mark.parametrize("command, assignment, option", [
    ("simulate", "V=30", "--velocity"), ("simulate", "Fz=1e5", "--fz"),
    ("map", "V=30", "--v-range"), ("map", "Fz=1e5", "--fz-range")])
def test_set_of_a_swept_parameter_is_a_conflict(tmp_path, capsys, command, assignment, option):
    point = (["--velocity", "50", "--fz", "1.5e5"] if command == "simulate"
             else ["--v-range", "20:40:2", "--fz-range", "2e4:4e4:2", "--no-progress"])
    rc = main([command, "--model", "nonlinear5", *point, "--set", assignment, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and f"--set {assignment.replace('1e5', '100000')} conflicts with {option}" in err
    assert not (tmp_path / "history.csv").exists() and not (tmp_path / "partial").exists()


def test_netcdf_history_carries_units(tmp_path, compiled):
    import xarray as xr

    m = compiled("nonlinear9")
    r = simulate(m, m.param_vector(V=40.0, Fz=5e4), SimulationOptions(t_end=0.5, window=0.25))
    with xr.open_dataset(r.save(tmp_path / "history.nc"), engine="h5netcdf") as ds:
        assert ds["t"].attrs["units"] == "s" and ds["psi"].attrs["units"] == "rad"
        assert ds["eta_dot"].attrs["units"] == "m/s" and ds["out_F_gas"].attrs["units"] == "N"
        assert all("units" in ds[v].attrs for v in ds.data_vars)
