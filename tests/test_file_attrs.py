"""NetCDF metadata of map.nc and history.nc: CF conventions, a long_name and definition on every
variable, settings as flat values (never JSON or Python reprs), and old files still readable."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from nlgshimmy.analysis.figures.nonlinear_figures import plot_amplitude_surfaces, simulation_attrs
from nlgshimmy.analysis.nonlinear.file_attrs import options_from_attrs
from nlgshimmy.analysis.nonlinear.maps import ShimmyMap, plan_map, run_map
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate
from nlgshimmy.model.parameters import load_parameter_set

SIM = SimulationOptions(t_end=3.0, window=1.0)


def _check_common(ds: xr.Dataset, model) -> None:
    assert ds.attrs["Conventions"] == "CF-1.10"
    assert ds.attrs["model"] == model.name and ds.attrs["model_hash"] == model.hash
    for name in [*ds.data_vars, *ds.coords]:
        assert ds[name].attrs.get("long_name"), name
        assert ds[name].attrs.get("comment") or name in ("V", "Fz"), name
    for key, value in ds.attrs.items():  # no JSON and no Python repr anywhere
        if isinstance(value, str):
            assert not value.lstrip().startswith(("{", "[")) and "StateLimits(" not in value, key
    assert ds.attrs["sim_t_end"] == 3.0
    assert ds.attrs["sim_method"].startswith("generated: Dormand-Prince 5(4)")
    assert ds.attrs["sim_limits_state_abs_max_psi"] == 1.0
    assert ds.attrs["sim_limits_divergence_factor"] == 10.0
    assert ds.attrs["p_k_psi"] == pytest.approx(load_parameter_set("seed-table1")["k_psi"])
    assert isinstance(ds.attrs["version_numpy"], str)


def test_map_file_attributes(tmp_path, compiled):
    m = compiled("nonlinear5")
    plan = plan_map(m, [20.0, 60.0], [3e4, 1.2e5], sim=SIM)
    run_map(plan, tmp_path, progress=False)
    ds = ShimmyMap.load(tmp_path / "map.nc").dataset
    _check_common(ds, m)
    assert "half the peak-to-peak value of psi" in ds["psi_amp"].attrs["comment"]
    assert "last 1 s of 3 s" in ds["psi_amp"].attrs["comment"]
    assert ds["V"].attrs["units"] == "m/s" and ds["Fz"].attrs["units"] == "N"
    assert ds.attrs["metric_growth_tol"] == 0.01 and ds.attrs["metric_stable_amplitude"] == 1e-3
    assert "p_V" not in ds.attrs and "p_Fz" not in ds.attrs  # they are the coordinates
    assert simulation_attrs(ds)["psi0"] == 0.02


def test_history_file_attributes(tmp_path, compiled):
    m = compiled("nonlinear5")
    r = simulate(m, m.param_vector(V=40.0, Fz=6e4), SIM)
    ds = xr.open_dataset(r.save(tmp_path / "history.nc"), engine="h5netcdf").load()
    _check_common(ds, m)
    assert ds.attrs["p_V"] == 40.0 and ds.attrs["p_Fz"] == 6e4 and ds.attrs["status"] == "ok"
    assert ds["psi"].attrs["units"] == "rad" and ds["t"].attrs["units"] == "s"
    assert ds["psi"].attrs["long_name"] == "torsion of the strut end about the strut axis"
    assert ds["out_e_eff"].attrs["long_name"] == "effective (ground) caster length"
    assert "sim_start = 'paper'" in ds["t"].attrs["comment"]


def test_every_output_of_the_registered_models_says_what_it_is():
    from nlgshimmy.model import REGISTRY, get_model

    for name in REGISTRY:
        sm = get_model(name)
        missing = [k for k in sm.outputs if not sm.output_descriptions.get(k)]
        assert not missing, (name, missing)


def test_old_map_files_still_load(tmp_path):
    """A map.nc written before the flat layout (options as JSON) loads and plots."""
    V, F = np.array([10.0, 20.0]), np.array([1e4, 2e4])
    amp = np.array([[0.0, 0.1], [0.05, 0.2]])
    ds = xr.Dataset({"psi_amp": (("V", "Fz"), amp), "delta_amp": (("V", "Fz"), amp / 2)},
                    coords={"V": V, "Fz": F},
                    attrs={"model": "old", "simulation_options": json.dumps({"t_end": 30.0, "psi0": 0.02,
                                                                             "limits": "StateLimits()"}),
                           "metric_options": json.dumps({"growth_tol": 0.02})})
    ds.to_netcdf(tmp_path / "old.nc", engine="h5netcdf")
    old = ShimmyMap.load(tmp_path / "old.nc")
    assert simulation_attrs(old.dataset)["t_end"] == 30.0
    assert options_from_attrs(old.dataset.attrs, "metric") == {"growth_tol": 0.02}
    plot_amplitude_surfaces(old, tmp_path / "fig11.png")
    assert (tmp_path / "fig11.png").stat().st_size > 0


def test_unreadable_option_attribute_is_a_clear_error():
    with pytest.raises(ValueError, match="simulation_options"):
        options_from_attrs({"simulation_options": "not json"}, "sim")
