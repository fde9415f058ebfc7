"""The result of one simulated run: samples, status, units, files and figures.

:class:`SimulationResult` is what :func:`.simulate.simulate` returns: the samples of a run
(states, outputs, time-varying inputs), its status and counters, with ``metrics()``,
``to_dataset()`` / ``save()`` (CSV or CF NetCDF) and ``plot()``. Kept apart from the
integrators so that the numerics and the file/figure side each stay small.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..figures.axes import param_unit  # the parameter tables only, no matplotlib

#: statuses of a run (also the generated run routine's status codes, in this order)
STATUSES = ("ok", "diverged", "failed", "state-limit")
#: the time coordinate of ``history.nc`` [s from the run's start]: not ``time``, which CF (and
#: compliance-checker) take for calendar time, needing ``units = "s since <date>"`` that a
#: simulation has not (a date there would also make xarray decode the samples as dates)
TIME_COORD = "t"

if TYPE_CHECKING:  # the options class lives with the integrators (no import cycle)
    from .simulate import SimulationOptions


@dataclass
class SimulationResult:
    """Samples of one run: ``t`` [k] s, ``x`` [n, k], ``y`` [ny, k] outputs, plus status.

    ``status`` is one of ``STATUSES``; ``t_stop`` the time reached [s]; ``message`` explains a
    status other than "ok". ``window_start`` marks the metrics window [s]. ``state_units`` and
    ``output_units`` are the SI units of the states and outputs ("" if unknown).
    ``integrator`` names the integrator; ``counters`` its work (steps, f_evals, rejected,
    layer_crossings, ... : deterministic, unlike times); ``extrema`` state name -> (t [k] s,
    value [k]) of the local extrema in the window refined on the dense output (generated
    integrator only; the metrics use them).
    """

    model: str
    state_names: list[str]
    output_names: list[str]
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    status: str
    t_stop: float
    window_start: float
    message: str = ""
    p: np.ndarray | None = None
    param_names: list[str] = field(default_factory=list)
    options: SimulationOptions | None = None
    state_units: list[str] = field(default_factory=list)
    output_units: list[str] = field(default_factory=list)
    model_hash: str = ""
    family: str = ""
    state_descriptions: list[str] = field(default_factory=list)
    output_descriptions: list[str] = field(default_factory=list)
    inputs: object | None = None  # the InputSchedule of a run with time-varying inputs

    def input_values(self) -> dict[str, np.ndarray]:
        """Scheduled parameter name -> its value at every sample [SI] ({} for step inputs)."""
        if self.inputs is None:
            return {}
        vals = self.inputs.at(self.t).reshape(self.t.size, -1)
        return {n: vals[:, j] for j, n in enumerate(self.inputs.names)}
    integrator: str = "cvodes"
    counters: dict = field(default_factory=dict)
    extrema: dict = field(default_factory=dict)

    def units(self) -> dict[str, str]:
        """name -> SI unit of ``time``, every state and every output ("" if unknown)."""
        out = {"time": "s"}
        out.update(zip(self.state_names, _pad(self.state_units, len(self.state_names)), strict=True))
        out.update(zip(self.output_names, _pad(self.output_units, len(self.output_names)), strict=True))
        return out

    def state(self, name: str) -> np.ndarray:
        return self.x[self.state_names.index(name)]

    def output(self, name: str) -> np.ndarray:
        return self.y[self.output_names.index(name)]

    def window_mask(self) -> np.ndarray:
        return self.t >= self.window_start - 1e-12

    def metrics(self, options=None):
        """Response metrics (:func:`nlgshimmy.analysis.nonlinear.metrics.response_metrics`)."""
        from .metrics import response_metrics

        return response_metrics(self, options)

    def to_dataset(self):
        """xarray Dataset with one variable per state and output (``out_<name>``) over ``t``
        (:data:`TIME_COORD`),
        in the conventions of ``map.nc`` (:mod:`.file_attrs`): ``long_name``, ``units`` (SI,
        omitted if unknown) and ``comment`` on every variable; ``Conventions``, model and hash,
        ``p_<name>`` parameters, ``sim_<option>`` options and versions as global attributes."""
        import xarray as xr

        from .file_attrs import common_attrs

        units = self.units()
        sampled = ("sampled at sim_sample_rate over the metrics window (from window_start) and at "
                   "sim_monitor_rate before it" if self.options is None or self.options.record == "window"
                   else "sampled at sim_sample_rate over the whole run")

        def attrs_of(name, long_name, what):
            a = {"long_name": long_name, "comment": f"{what}; {sampled}"}
            return {**a, "units": units[name]} if units.get(name) else a

        meaning = dict(zip(self.state_names, _pad(self.state_descriptions, len(self.state_names)),
                           strict=True))
        data = {n: (TIME_COORD, self.x[i], attrs_of(n, meaning[n] or f"state {n}", f"state {n} of model "
                                                f"{self.model}")) for i, n in enumerate(self.state_names)}
        said = dict(zip(self.output_names, _pad(self.output_descriptions, len(self.output_names)),
                        strict=True))
        data.update({f"out_{n}": (TIME_COORD, self.y[i], attrs_of(n, said[n] or f"output {n}",
                                                              f"output {n} of model {self.model}, a "
                                                              f"function of the state"))
                     for i, n in enumerate(self.output_names)})
        for n, v in self.input_values().items():  # time-varying inputs (piecewise-linear schedule)
            a = {"long_name": f"input {n}", "comment": f"parameter {n} following the input schedule "
                 f"(piecewise-linear between its knots); {sampled}"}
            unit = param_unit(n, self.family)
            data[f"in_{n}"] = (TIME_COORD, v, {**a, "units": unit} if unit else a)
        params = dict(zip(self.param_names, self.p, strict=True)) if self.p is not None else {}
        attrs = common_attrs(self.model, self.model_hash, self.family, params,
                             asdict(self.options) if self.options is not None else {},
                             f"nlgshimmy time history of model {self.model}")
        attrs.update({"status": self.status, "t_stop": self.t_stop, "window_start": self.window_start,
                      "message": self.message, "integrator": self.integrator})
        attrs.update({f"n_{k}": int(v) for k, v in self.counters.items()})  # the integrator's work
        start = ("the initial state" if self.options is None
                 else f"the start sim_start = {self.options.start!r}")
        time_attrs = {"long_name": "time since the start of the run", "units": "s",
                      "comment": f"simulated time from {start} "
                      "(docs/simulation.md: 'paper' for a model with a stroke is the strut extended on its "
                      "top-out stop and the inputs applied as steps; otherwise the static equilibrium), "
                      "with psi(0) = sim_psi0"}
        return xr.Dataset(data, coords={TIME_COORD: (TIME_COORD, self.t, time_attrs)}, attrs=attrs)

    def save(self, path: str | Path) -> Path:
        """Write ``.csv`` or ``.nc`` (NetCDF, h5netcdf, see :meth:`to_dataset`) by suffix.

        CSV: one header line of ``name [unit]`` columns (``time [s]``, the states, then the
        outputs, e.g. ``psi [rad],psi_dot [rad/s]``; bare ``name`` if the unit is unknown; a run
        with time-varying inputs adds ``in_<name> [unit]`` columns, e.g. ``in_V [m/s]``), then
        one row per sample (``np.loadtxt(path, delimiter=",", skiprows=1)`` reads it).
        """
        path = Path(path)
        if path.suffix == ".nc":
            from .file_attrs import encoding

            ds = self.to_dataset()
            ds.to_netcdf(path, engine="h5netcdf", encoding=encoding(ds))
        elif path.suffix == ".csv":
            units = self.units()
            inputs = self.input_values()
            units.update({f"in_{n}": param_unit(n, self.family) for n in inputs})
            header = ",".join(f"{n} [{units[n]}]" if units.get(n) else n
                              for n in ["time", *self.state_names, *self.output_names,
                                        *(f"in_{n}" for n in inputs)])
            table = np.column_stack([self.t, self.x.T, self.y.T, *inputs.values()])
            np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.10g")
        else:
            raise ValueError(f"time history path {path}: suffix must be .csv or .nc")
        return path

    def plot(self, path: str | Path | None = None, states=("psi", "delta", "beta", "eta"), ax=None):
        """Time histories of the named states the model has (Figs 12-14 bottom style)."""
        from ..figures.nonlinear_figures import plot_time_history

        return plot_time_history(self, path, states=states, axes=ax)


def _pad(units: list[str], n: int) -> list[str]:
    return (list(units) + [""] * n)[:n]
