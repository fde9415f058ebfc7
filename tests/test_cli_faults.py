"""Bad input and faults that used to give a traceback or a wrong answer: each gives its message
and exit code 2 (or, for sensitivity --at, the numbers of the value asked)."""

from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from nlgshimmy.cli import main
from nlgshimmy.model.parameters import ParameterError, load_parameter_set


def _err(capsys) -> str:
    return capsys.readouterr().err


@pytest.fixture
def readonly_dir(tmp_path):
    """An existing folder this process cannot write to (root ignores permission bits: /sys)."""
    if os.geteuid() == 0:
        yield Path("/sys")
    else:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o555)
        yield d
        d.chmod(0o755)


# --- argument parsing ------------------------------------------------------------------------
def test_a_negative_number_reaches_the_range_check(tmp_path, capsys):
    rc = main(["simulate", "--model", "nonlinear5", "--velocity", "50", "--fz", "-1e5",
               "--out", str(tmp_path)])
    assert rc == 2
    assert "parameter 'Fz' (vertical force from the airframe) = -100000 is outside" in _err(capsys)


@pytest.mark.parametrize("argv", [
    ["simulate", "--model", "nonlinear5", "--velocity", "50", "--fz", "1e5", "--t-e", "3", "--out", "x"],
    ["map", "--model", "nonlinear5", "--v-range", "10:20:2", "--fz-range", "2e4:3e4:2", "--chunk", "2",
     "--out", "x"],
    ["boundary", "--model", "linear5", "--values", "20", "--brack", "5", "--out", "x"],
])
def test_option_abbreviations_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and "unrecognized arguments" in _err(capsys)


def test_an_infinite_range_is_a_message_not_a_numpy_warning(tmp_path, capsys):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc = main(["map", "--model", "nonlinear5", "--v-range", "10:inf:3", "--fz-range", "2e4:3e4:2",
                   "--out", str(tmp_path)])
    assert rc == 2 and "--v-range: start and stop must be finite numbers, got '10:inf:3'" in _err(capsys)


# --- parameter files -------------------------------------------------------------------------
def test_a_non_utf8_parameter_file_is_a_message(tmp_path, capsys):
    f = tmp_path / "latin1.toml"
    f.write_bytes('name = "gear"\nbase = "seed-table1"\n# r\xe9glage\n'.encode("latin-1"))
    rc = main(["boundary", "--model", "linear5", "--values", "20", "--params", str(f),
               "--out", str(tmp_path)])
    assert rc == 2 and f"parameter file '{f}' is not UTF-8 text" in _err(capsys)


def test_params_naming_a_folder_is_a_message(tmp_path, capsys):
    rc = main(["boundary", "--model", "linear5", "--values", "20", "--params", str(tmp_path),
               "--out", str(tmp_path / "o")])
    assert rc == 2 and f"parameter file '{tmp_path}' is a folder" in _err(capsys)


def test_a_relative_base_resolves_against_its_own_folder(tmp_path, monkeypatch):
    sub = tmp_path / "sets"
    sub.mkdir()
    (sub / "stiff.toml").write_text('base = "seed-table1"\n[parameters]\nk_psi = 5e5\n')
    (sub / "stiff_damped.toml").write_text('base = "stiff.toml"\n[parameters]\nc_psi = 9.0\n')
    monkeypatch.chdir(tmp_path)  # not the files' folder
    s = load_parameter_set("sets/stiff_damped.toml")
    assert s["k_psi"] == 5e5 and s["c_psi"] == 9.0
    (tmp_path / "stiff.toml").write_text('base = "seed-table1"\n[parameters]\nk_psi = 1e5\n')
    assert load_parameter_set("sets/stiff_damped.toml")["k_psi"] == 5e5  # never the cwd's file
    (sub / "missing_base.toml").write_text('base = "nowhere.toml"\n')
    with pytest.raises(ParameterError, match=f"{sub / 'nowhere.toml'}"):
        load_parameter_set(sub / "missing_base.toml")


# --- the generated folder --------------------------------------------------------------------
def test_a_generated_dir_that_is_a_file_is_a_message(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    env = {**os.environ, "NLGSHIMMY_GENERATED_DIR": str(blocker)}
    res = subprocess.run([sys.executable, "-m", "nlgshimmy", "regenerate", "--model", "linear5"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert f"cannot write the generated model code of linear5 to $NLGSHIMMY_GENERATED_DIR = {blocker}" \
        in res.stderr


def test_a_read_only_generated_dir_is_a_message(readonly_dir):
    env = {**os.environ, "NLGSHIMMY_GENERATED_DIR": str(readonly_dir / "nlgshimmy-generated")}
    res = subprocess.run([sys.executable, "-m", "nlgshimmy", "regenerate", "--model", "linear5"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert "set NLGSHIMMY_GENERATED_DIR to a writable folder" in res.stderr


# --- --out checked before computing ----------------------------------------------------------
COMMANDS = {
    "boundary": ["boundary", "--model", "linear5", "--values", "20,40"],
    "sensitivity": ["sensitivity", "--model", "linear5", "--values", "20,40"],
    "charts": ["charts", "--quick"],
    "reproduce": ["reproduce", "--quick", "--no-progress"],
}


@pytest.fixture
def no_computing(monkeypatch):
    """Fail the test if a command starts computing (the --out check must come first)."""
    from nlgshimmy.analysis import reproduce
    from nlgshimmy.analysis.figures import linear_charts
    from nlgshimmy.analysis.linear import boundary, sensitivity

    def boom(*a, **k):
        raise AssertionError("computed before checking --out")

    monkeypatch.setattr(boundary, "stability_boundary", boom)
    monkeypatch.setattr(sensitivity, "boundary_sensitivity", boom)
    monkeypatch.setattr(linear_charts, "make_charts", boom)
    monkeypatch.setattr(reproduce, "reproduce", boom)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_out_an_existing_file_is_refused_before_computing(tmp_path, capsys, command, no_computing):
    target = tmp_path / "a_file"
    target.write_text("keep me")
    assert main([*COMMANDS[command], "--out", str(target)]) == 2
    assert f"--out {target}: is an existing file, not a folder" in _err(capsys)
    assert target.read_text() == "keep me"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_out_a_read_only_folder_is_refused_before_computing(capsys, command, readonly_dir, no_computing):
    assert main([*COMMANDS[command], "--out", str(readonly_dir)]) == 2
    assert f"--out {readonly_dir}: cannot write to this folder" in _err(capsys)


def test_heatmap_of_one_point_is_a_message(tmp_path, capsys):
    rc = main(["boundary", "--model", "linear5", "--values", "20,40", "--heatmap", "1",
               "--out", str(tmp_path)])
    assert rc == 2 and "--heatmap 1 is outside its valid range: 0 (no heat map) or an integer >= 2" \
        in _err(capsys)


# --- sensitivity ------------------------------------------------------------------------------
def _tornado_scores(out: Path, along_value: float) -> dict[str, float]:
    with open(out / "sensitivity.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["V"]) == along_value]
    return {r["parameter"]: float(r["normalized"]) for r in rows}


def test_sensitivity_at_a_value_outside_the_sweep_is_computed_there(tmp_path, capsys):
    rc = main(["sensitivity", "--model", "linear5", "--values", "20,40", "--at", "30",
               "--out", str(tmp_path)])
    cap = capsys.readouterr()
    assert rc == 0 and "added it to the sweep" in cap.err and "at V = 30" in cap.out
    at30, at20 = _tornado_scores(tmp_path, 30.0), _tornado_scores(tmp_path, 20.0)
    assert at30 and at20 and at30["k_alpha"] != pytest.approx(at20["k_alpha"], rel=1e-6)
    line = next(ln for ln in cap.out.splitlines() if " k_alpha " in ln)
    assert float(line.split()[2]) == pytest.approx(at30["k_alpha"], rel=1e-3)  # the row computed at 30


def test_sensitivity_ranking_refuses_a_value_it_has_not_computed(compiled):
    from nlgshimmy.analysis.linear.sensitivity import boundary_sensitivity

    res = boundary_sensitivity(compiled("linear5"), [20.0, 40.0])
    name, score, *_ = res.ranking(40.0)[0]
    assert score == pytest.approx(res.normalized[1][res.names.index(name)])
    with pytest.raises(ValueError, match="at = 30 is not one of the swept values of V"):
        res.ranking(30.0)


def test_sensitivity_at_a_row_without_crossing_says_so(compiled):
    from nlgshimmy.analysis.linear.sensitivity import boundary_sensitivity

    res = boundary_sensitivity(compiled("linear5"), [20.0, 40.0], locate_range=(0.0, 6.5e4))
    assert np.isnan(res.critical[1]) and not np.isnan(res.critical[0])
    assert res.ranking(40.0) == []
    assert "no Fz_crit in [0, 65000] at V = 40" in res.table(40.0)


def test_sensitivity_of_the_swept_parameter_only_says_why_nothing_is_ranked(tmp_path, capsys):
    rc = main(["sensitivity", "--model", "linear5", "--values", "20,40", "--params-of-interest", "V",
               "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "()" not in out and "no crossing" not in out
    assert "no design parameter to rank (V is the swept operating condition" in out
    assert "(swept operating condition, not ranked)" in out


# --- simulate: bounded memory, progress --------------------------------------------------------
def test_simulate_refuses_a_history_over_the_memory_limit(tmp_path, capsys):
    rc = main(["simulate", "--model", "coulomb9", "--velocity", "50", "--fz", "1.5e5", "--t-end", "1e9",
               "--out", str(tmp_path)])
    err = _err(capsys)
    assert rc == 2 and "--t-end = 1e+09 s would keep" in err
    assert "more than the limit --max-memory = 2000 MB" in err
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_memory_estimate_matches_the_kept_samples(compiled):
    from nlgshimmy.analysis.nonlinear.simulate import (
        DEFAULT_MAX_MEMORY,
        SimulationOptions,
        history_bytes,
        simulate,
    )
    from nlgshimmy.commands.nonlinear import DEFAULT_MAX_MEMORY_MB

    m = compiled("nonlinear5")
    for record in ("full", "window"):
        opts = SimulationOptions(t_end=3.0, window=1.0, record=record)
        r = simulate(m, m.param_vector(V=50.0, Fz=1e5), opts)
        kept = r.t.nbytes + r.x.nbytes + r.y.nbytes
        assert history_bytes(m, opts) == kept
    assert DEFAULT_MAX_MEMORY_MB * 1e6 == DEFAULT_MAX_MEMORY


def test_simulate_shows_progress_on_stderr(compiled, capsys, monkeypatch):
    from nlgshimmy.analysis.nonlinear import simulate as sim_mod

    monkeypatch.setattr(sim_mod, "PROGRESS_DELAY", 0.0)
    m = compiled("nonlinear5")
    sim_mod.simulate(m, m.param_vector(V=50.0, Fz=1e5), sim_mod.SimulationOptions(t_end=12.0, window=1.0),
                     progress=True)
    err = _err(capsys)
    assert "simulated" in err and "12/12 s" in err


# --- dask scheduler ---------------------------------------------------------------------------
def test_a_scheduler_address_answering_garbage_is_a_message_without_stray_errors(tmp_path):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conn.sendall(b"\xff" * 64)  # not the dask protocol

    threading.Thread(target=serve, daemon=True).start()
    try:
        res = subprocess.run([sys.executable, "-m", "nlgshimmy", "map", "--model", "nonlinear5", "--v-range",
                              "10:20:2", "--fz-range", "2e4:3e4:2", "--scheduler",
                              f"tcp://127.0.0.1:{srv.getsockname()[1]}", "--timeout", "2", "--no-progress",
                              "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    finally:
        srv.close()
    assert res.returncode == 2 and "--scheduler 'tcp://127.0.0.1:" in res.stderr, res.stderr
    assert "Exception ignored" not in res.stderr and "Traceback" not in res.stderr, res.stderr
