"""CF checks (those compliance-checker 6.1 reported) on a map and a time-history file, read
with h5netcdf directly (what any NetCDF reader sees, not xarray's decoding); the checker's CF
suite on maps, histories, a cycle branch and an atlas; and the atlas's refusal of a map that is
not its model's."""

from __future__ import annotations

import json
import re

import h5netcdf
import numpy as np
import pytest

from nlgshimmy.cli import main

MAP = ["--v-range", "30:60:2", "--fz-range", "5e4:1e5:2", "--t-end", "3", "--workers", "1",
       "--no-plot", "--no-progress"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("cf")
    assert main(["map", "--model", "nonlinear5", *MAP, "--out", str(out / "map")]) == 0
    assert main(["simulate", "--model", "nonlinear5", "--velocity", "30", "--fz", "5e4", "--t-end", "2",
                 "--format", "nc", "--out", str(out / "sim")]) == 0
    return {"map": out / "map" / "map.nc", "history": out / "sim" / "history.nc"}


@pytest.fixture(scope="module")
def more_files(tmp_path_factory):
    """A multi-start map (start and attractor dimensions) and a history under time-varying
    inputs (in_V, in_Fz): the other variables the writers make."""
    from nlgshimmy.analysis.nonlinear.inputs import ROLLOUT_EXAMPLE

    out = tmp_path_factory.mktemp("cf_more")
    assert main(["map", "--model", "nonlinear5", *MAP, "--starts", "psi0=0.2", "--out", str(out / "ms")]) == 0
    assert main(["simulate", "--model", "nonlinear5", "--inputs", str(ROLLOUT_EXAMPLE), "--t-end", "2",
                 "--format", "nc", "--out", str(out / "in")]) == 0
    return {"multi-start map": out / "ms" / "map.nc", "history with inputs": out / "in" / "history.nc"}


@pytest.fixture(scope="module")
def bifurcation_files(tmp_path_factory):
    """A limit-cycle branch and a small atlas (seconds each)."""
    out = tmp_path_factory.mktemp("cf_bif")
    assert main(["cycles", "--model", "nonlinear5", "--free", "Fz", "--at", "60000", "--set", "V=40",
                 "--range", "3e4:1.5e5", "--out", str(out / "cyc")]) == 0
    assert main(["atlas", "--model", "nonlinear5", "--v-range", "20:40", "--fz-range", "5e4:1e5",
                 "--slices", "2", "--probes", "0", "--workers", "1", "--no-progress",
                 "--out", str(out / "at")]) == 0
    return {"cycles": out / "cyc" / "cycles.nc", "atlas": out / "at" / "atlas.nc"}


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


@pytest.mark.parametrize("kind, coords", [("map", ("V", "Fz")), ("history", ("t",))])
def test_cf_points(files, kind, coords):
    with h5netcdf.File(files[kind], "r") as f:
        attrs = {k: _text(v) for k, v in f.attrs.items()}
        assert attrs["Conventions"] == "CF-1.10"
        assert re.fullmatch(r".+ \(nlgshimmy \d+\.\d+\.\d+\)", attrs["history"]), attrs["history"]
        assert attrs["sim_method"].startswith("generated: Dormand-Prince"), attrs["sim_method"]
        for c in coords:
            assert "_FillValue" not in f.variables[c].attrs, c  # CF: no missing values in coordinates
        for name, var in f.variables.items():
            a = var.attrs
            assert "long_name" in a, name
            if "flag_values" in a:
                assert len(np.atleast_1d(a["flag_values"])) == len(_text(a["flag_meanings"]).split()), name
            elif var.dtype.kind == "f":
                assert "units" in a, name
        if kind == "history":  # seconds from the run's start: no calendar time (CF's 'time')
            assert "time" not in f.variables
            t = f.variables["t"].attrs
            assert "standard_name" not in t and _text(t["units"]) == "s"


@pytest.mark.parametrize("kind", ["map", "history", "multi-start map", "history with inputs",
                                  "cycles", "atlas"])
def test_compliance_checker_finds_nothing(request, kind, tmp_path):
    """The IOOS compliance-checker's CF suite, at the version the files claim: no finding of
    any priority (high: errors such as a ``_FillValue`` on a coordinate or time units without
    ``since``; medium: warnings; low: suggestions)."""
    runner = pytest.importorskip("compliance_checker.runner",
                                 reason="compliance-checker not installed (pip install .[test])")
    from nlgshimmy.analysis.nonlinear.file_attrs import CONVENTIONS

    runner.CheckSuite.load_all_available_checkers()
    test = "cf:" + CONVENTIONS.removeprefix("CF-")
    report = tmp_path / "report.json"
    fixture = ("files" if kind in ("map", "history") else
               "bifurcation_files" if kind in ("cycles", "atlas") else "more_files")
    files = request.getfixturevalue(fixture)
    runner.ComplianceChecker.run_checker(str(files[kind]), [test], 0, "strict",
                                         output_filename=str(report), output_format="json")
    result = json.loads(report.read_text())[test]
    assert result["testname"] == test and result["possible_points"] > 50  # the suite ran
    found = {p: [(r["name"], r["msgs"]) for r in result[f"{p}_priorities"] if r["msgs"]]
             for p in ("high", "medium", "low")}
    assert found == {"high": [], "medium": [], "low": []}, found


def test_atlas_refuses_another_models_or_parameters_map(files, tmp_path, capsys):
    assert main(["atlas", "--model", "somieski1997", "--map", str(files["map"]),
                 "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "computed with model 'nonlinear5'" in err and "not somieski1997" in err
    assert main(["atlas", "--model", "nonlinear5", "--set", "c_psi=400", "--map", str(files["map"]),
                 "--out", str(tmp_path / "b")]) == 2
    assert "computed with other parameters (c_psi = 300.0 in the map, 400 here)" in capsys.readouterr().err
