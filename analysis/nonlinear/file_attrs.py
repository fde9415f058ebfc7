"""Metadata conventions shared by the NetCDF files (``map.nc``, ``history.nc``).

Both follow CF-1.10 where it applies: a global ``Conventions`` attribute, ``long_name`` and
``units`` on every variable, ``comment`` with how the variable is defined, ``flag_values`` /
``flag_meanings`` on coded variables. Settings are flat numeric (or plain text) global
attributes that any NetCDF reader shows as values, never JSON or Python reprs:
``p_<name>`` the parameters [SI], ``sim_<option>`` the simulation options (limits as
``sim_limits_state_abs_max_<state>``, ``sim_limits_output_min_<output>``,
``sim_limits_divergence_factor``), ``metric_<option>`` the metric options and
``version_<library>`` the library versions. Files written before this layout (options as
JSON strings) are still read by :func:`options_from_attrs`. ``history`` says by which
command the file was made; coordinates carry no ``_FillValue`` (:func:`encoding`:
CF forbids missing values in a coordinate), and ``sim_method`` names the method that ran
(the generated integrator's, not CVODES's unused ``method``).
"""

from __future__ import annotations

import json
import math
import platform
import sys
from collections.abc import Mapping

import numpy as np

CONVENTIONS = "CF-1.10"
#: the attribute that held a prefix's options as JSON in files written before the flat layout
LEGACY_KEYS = {"sim": "simulation_options", "metric": "metric_options", "version": "versions"}


def without_history(dataset):
    """A shallow copy of ``dataset`` without its ``history`` attribute (when and by which
    command it was written): what two runs of the same computation must agree on."""
    out = dataset.copy()
    out.attrs.pop("history", None)
    return out


def read_dataset(path):
    """The whole NetCDF file at ``path`` (h5netcdf) as an in-memory xarray Dataset; the file
    is closed again (so it can be replaced while the result is used)."""
    import xarray as xr

    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


def _attr_value(value):
    """A NetCDF attribute value: numbers as float/int, booleans as 0/1, None/NaN as NaN, text."""
    if isinstance(value, bool | np.bool_):
        return int(value)
    if value is None:
        return math.nan
    if isinstance(value, int | float | np.integer | np.floating):
        return value.item() if hasattr(value, "item") else value
    return str(value)


def flat_attrs(prefix: str, values: Mapping) -> dict:
    """``{prefix_key: value}`` with nested mappings flattened as ``prefix_key_subkey``."""
    out = {}
    for key, value in values.items():
        name = f"{prefix}_{key}"
        if isinstance(value, Mapping):
            out.update(flat_attrs(name, value))
        else:
            out[name] = _attr_value(value)
    return out


def options_from_attrs(attrs: Mapping, prefix: str) -> dict:
    """The ``prefix_*`` attributes as ``{key: value}`` (``sim``, ``metric``, ``version``), or
    the old JSON attribute of files written before the flat layout ({} if neither)."""
    start, old_key = f"{prefix}_", LEGACY_KEYS.get(prefix, "")
    flat = {k[len(start):]: (v.item() if hasattr(v, "item") else v)
            for k, v in attrs.items() if k.startswith(start) and k != old_key}
    if flat:
        return flat
    legacy = attrs.get(old_key)
    if legacy is None:
        return {}
    try:
        return dict(json.loads(legacy))
    except (TypeError, ValueError):
        raise ValueError(f"attribute {LEGACY_KEYS[prefix]!r} is neither the flat {start}* layout nor "
                         f"the older JSON text: {str(legacy)[:80]!r}") from None


def versions() -> dict[str, str]:
    """Library versions recorded in every file."""
    import casadi
    import scipy
    import xarray

    import nlgshimmy

    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "casadi": casadi.__version__, "xarray": xarray.__version__, "nlgshimmy": nlgshimmy.__version__}


#: what the generated integrator runs for each ``stiffness`` (docs/simulation.md)
GENERATED_METHODS = {"auto": "Dormand-Prince 5(4), switched to Rosenbrock ROS4 while the explicit step "
                             "is stability-limited",
                     "explicit": "Dormand-Prince 5(4)", "implicit": "Rosenbrock ROS4"}


def history_line() -> str:
    """CF ``history``: the command (or Python program) that made the file and the nlgshimmy
    version. No timestamp, so that the same command gives the same file (maps computed serially,
    on dask or resumed compare identical); the file's own time says when."""
    import shlex
    from pathlib import Path

    import nlgshimmy

    prog = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path("python")
    is_cli = prog.name == "nlgshimmy" or (prog.name == "__main__.py" and prog.parent.name == "nlgshimmy")
    command = ("nlgshimmy " + shlex.join(sys.argv[1:]) if is_cli
               else f"{shlex.quote(str(prog))} (a Python program using the nlgshimmy API)")
    return f"{command} (nlgshimmy {nlgshimmy.__version__})"


def encoding(dataset) -> dict:
    """``to_netcdf`` encoding: no ``_FillValue`` on the coordinates (xarray adds NaN by default)."""
    return {name: {"_FillValue": None} for name in dataset.coords}


def cf_globals(title: str) -> dict:
    """The CF global attributes every file carries: Conventions, title, source, history and
    the versions (``version_<package>``)."""
    import nlgshimmy

    return {"Conventions": CONVENTIONS, "title": title, "source": f"nlgshimmy {nlgshimmy.__version__}",
            "history": history_line(), **flat_attrs("version", versions())}


def common_attrs(model: str, model_hash: str, family: str, params: Mapping[str, float], sim: Mapping,
                 title: str) -> dict:
    """Global attributes of a simulation's file: :func:`cf_globals`, model and hash, flat
    parameters and simulation options."""
    attrs = {**cf_globals(title), "model": model, "model_hash": model_hash, "family": family}
    attrs.update({f"p_{k}": float(v) for k, v in params.items()})
    if sim.get("integrator") == "generated":  # CVODES's method is not used: say what ran
        ran = GENERATED_METHODS.get(sim.get("stiffness"), sim.get("stiffness"))
        sim = {**sim, "method": f"generated: {ran}"}
    attrs.update(flat_attrs("sim", sim))
    return attrs
