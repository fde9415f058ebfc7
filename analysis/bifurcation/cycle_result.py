"""The result of a limit-cycle continuation: :class:`CycleBranch` (the points, their Floquet
multipliers and stability, save/load as NetCDF, plot) and its :class:`SpecialPoint` s (Hopf
ends, LPC, PD and NS points located on the branch). Built by :mod:`.cycles`."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import continuation as cont

#: kinds of special points on a cycle branch
SPECIAL_KINDS = ("hopf", "LPC", "PD", "NS")


@dataclass
class SpecialPoint:
    """A located point of a cycle branch: kind in SPECIAL_KINDS, parameter, period, amps."""

    kind: str
    index: int  # the branch point before it
    parameter: float
    period: float
    amplitudes: list[float]
    multipliers: list[complex] = field(default_factory=list)
    located: bool = True
    u: np.ndarray | None = field(default=None, repr=False)  # the cycle (not saved)
    mesh: np.ndarray | None = field(default=None, repr=False)  # the mesh of u (not saved)


@dataclass
class CycleBranch:
    """One continued branch of limit cycles (SI units; arrays over the m points).

    parameter [m] of ``free``; period [m] s; amplitudes [m, n] (half peak-to-peak of each
    state); multipliers [m, n] (complex, trivial one first); n_unstable [m] (multipliers
    certainly outside the unit circle besides the trivial one); uncertain [m] (a multiplier
    within the accuracy margin above the circle, none beyond it); stable [m] (neither);
    iterations [m] (Newton); profiles [m, nodes, n] node values on each point's mesh
    [m, ntst+1] (NaN-padded where ntst varies; a restart point, ``mesh_of(i)``);
    trivial_error [m] = |mu_trivial - 1| and mesh_error [m] (the largest estimated error of
    the cycle in units of its amplitudes) as checks of the discretization, against the bounds
    trivial_tol and mesh_tol; check: the doubled-mesh recomputation
    (``cycle_check.check_branch``); notes: what the continuation did on the way (a jump
    retried with a shorter step).
    """

    model: str
    model_hash: str
    free: str
    state_names: list[str]
    parameter: np.ndarray
    period: np.ndarray
    amplitudes: np.ndarray
    multipliers: np.ndarray
    n_unstable: np.ndarray
    iterations: np.ndarray
    trivial_error: np.ndarray
    profiles: np.ndarray
    mesh: np.ndarray
    ncol: int
    status: str
    message: str
    start: str
    params: dict[str, float] = field(default_factory=dict)
    special: list[SpecialPoint] = field(default_factory=list)
    elapsed: float = 0.0
    uncertain: np.ndarray | None = None
    mesh_error: np.ndarray | None = None
    mesh_tol: float = float("nan")
    trivial_tol: float = float("nan")
    check: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        m = len(self.parameter)
        self.mesh = np.atleast_2d(np.asarray(self.mesh, dtype=float))
        if len(self.mesh) == 1 and m != 1:  # one mesh for every point
            self.mesh = np.repeat(self.mesh, m, axis=0)
        if self.uncertain is None:
            self.uncertain = np.zeros(m, dtype=bool)
        if self.mesh_error is None:
            self.mesh_error = np.full(m, np.nan)

    @property
    def stable(self) -> np.ndarray:
        return (self.n_unstable == 0) & ~self.uncertain

    @property
    def failed(self) -> bool:
        """The branch ended because a step failed, or was cut at a jump."""
        return self.status in cont.FAILED or self.status == "jumped"

    def mesh_of(self, i: int) -> np.ndarray:
        """The mesh [ntst_i + 1] of point i."""
        return self.mesh[i][~np.isnan(self.mesh[i])]

    @property
    def ntst(self) -> np.ndarray:
        """Mesh intervals of every point [m]."""
        return np.sum(~np.isnan(self.mesh), axis=1) - 1

    def accuracy(self) -> list[str]:
        """Warnings about the discretization (empty when every point is within its bounds)."""
        out = []
        # next to a fold a second multiplier meets the trivial one (a Jordan block at 1 whose
        # discretization splits it by ~sqrt(error)): |mu_1 - 1| says nothing there
        near_fold = {k for s in self.special if s.kind == "LPC" for k in (s.index, s.index + 1)}
        triv = self.trivial_error.copy()
        triv[[k for k in near_fold if k < len(self)]] = 0.0
        for name, val, bound in (("mesh error estimate", self.mesh_error, self.mesh_tol),
                                 ("trivial multiplier error |mu_1 - 1| (away from folds)", triv,
                                  self.trivial_tol)):
            bad = np.flatnonzero(val > bound) if np.isfinite(bound) else []
            if len(bad):
                worst = bad[np.argmax(val[bad])]
                out.append(f"{name} above {bound:g} at {len(bad)} of {len(self)} points (largest "
                           f"{val[worst]:.3g} at {self.free} = {self.parameter[worst]:.8g})")
        # next to a special point a multiplier passes the unit circle: uncertain by nature
        near = [k for s in self.special for k in (s.index, s.index + 1) if k < len(self)]
        far = self.uncertain.copy()
        far[near] = False
        if far.any():
            out.append(f"stability uncertain at {int(far.sum())} points away from special points "
                       "(a multiplier above 1 by less than 10 x the trivial multiplier's error)")
        if self.check.get("failed"):
            out.append(f"{self.check['failed']} doubled-mesh recomputations did not converge")
        for key, bound in (("amplitude", 1e-2), ("period", 1e-3), ("fold", 1e-3)):
            v = self.check.get(key)
            if v is not None and np.isfinite(v) and v > bound:
                out.append(f"doubled mesh changes the {key} by {100 * v:.3g} % (> {100 * bound:g} %)")
        return out

    @property
    def last_good(self) -> dict:
        """The last converged cycle: parameter, period and amplitudes by state."""
        return {self.free: float(self.parameter[-1]), "period": float(self.period[-1]),
                **{n: float(a) for n, a in zip(self.state_names, self.amplitudes[-1], strict=True)}}

    def amplitude(self, state: str) -> np.ndarray:
        return self.amplitudes[:, self.state_names.index(state)]

    def __len__(self) -> int:
        return len(self.parameter)

    @property
    def accurate(self) -> bool:
        """Every point within the mesh and trivial-multiplier bounds, no uncertain label, and
        the doubled-mesh check (if run) within its bounds (:meth:`accuracy` says why not)."""
        return not self.accuracy()

    def summary(self) -> str:
        lines = [f"{self.model}: {len(self)} cycles, {self.free} in [{self.parameter.min():.6g}, "
                 f"{self.parameter.max():.6g}], start {self.start}, status {self.status}"
                 + (f" ({self.message})" if self.message else "")
                 + ("" if self.accurate else ", accuracy: see the warnings below")]
        shown = [n for n in self.state_names if n in ("psi", "delta")] or self.state_names
        for sp_ in self.special:
            amp = ", ".join(f"{n} {a:.4g}" for n, a in zip(self.state_names, sp_.amplitudes,
                                                            strict=True) if n in shown)
            lines.append(f"  {sp_.kind:4s} at {self.free} = {sp_.parameter:.8g}, T = "
                         f"{sp_.period:.6g} s, {amp}" + ("" if sp_.located else " (not located)"))
        lg = self.last_good
        lines.append(f"  last good point: {self.free} = {lg[self.free]:.8g}, T = {lg['period']:.6g} s")
        nt = self.ntst
        lines.append(f"  mesh: ntst {nt.min()}" + (f"..{nt.max()}" if nt.max() > nt.min() else "")
                     + f" x ncol {self.ncol}; largest error estimate {np.nanmax(self.mesh_error):.2g}"
                     f" (tol {self.mesh_tol:g}), largest |mu_1 - 1| {np.max(self.trivial_error):.2g}"
                     f" (bound {self.trivial_tol:g})")
        if self.check:
            c = self.check
            lines.append(f"  doubled-mesh check at {c['points']} points: amplitude changes by at most "
                         f"{100 * c['amplitude']:.3g} %, period by {100 * c['period']:.3g} %"
                         + (f", fold location by {100 * c['fold']:.3g} %"
                            if np.isfinite(c.get("fold", np.nan)) else ""))
        lines += [f"  note: {n}" for n in self.notes]
        lines += [f"  WARNING: {w}" for w in self.accuracy()]
        return "\n".join(lines)

    # --- files -------------------------------------------------------------------------
    def to_dataset(self):
        """xarray Dataset over ``point`` (CF-1.10 as ``map.nc``: ``long_name`` and, where one
        unit holds, ``units`` on every variable; conventions, title, history and versions)."""
        import xarray as xr

        from ..figures.axes import param_unit
        from ..nonlinear.file_attrs import cf_globals

        mu = self.multipliers
        unit = param_unit(self.free)
        one = {"units": "1"}
        per_state = "in each state's SI unit (rad, m, rad/s, m/s; see the model's state table)"
        data = {
            "parameter": ("point", self.parameter,
                          {"long_name": f"continuation parameter {self.free}",
                           **({"units": unit} if unit else {})}),
            "period": ("point", self.period, {"long_name": "period of the cycle", "units": "s"}),
            "amplitude": (("point", "state"), self.amplitudes,
                          {"long_name": "half peak-to-peak amplitude of each state over the cycle",
                           "comment": per_state}),
            "multiplier_real": (("point", "multiplier"), mu.real,
                                {"long_name": "Floquet multipliers, real part (the trivial one first)",
                                 **one}),
            "multiplier_imag": (("point", "multiplier"), mu.imag,
                                {"long_name": "Floquet multipliers, imaginary part", **one}),
            "n_unstable": ("point", self.n_unstable.astype(np.int64),
                           {"long_name": "multipliers certainly outside the unit circle besides "
                                         "the trivial one"}),
            "iterations": ("point", self.iterations.astype(np.int64),
                           {"long_name": "Newton iterations of the corrector"}),
            "trivial_error": ("point", self.trivial_error,
                              {"long_name": "distance of the trivial multiplier from 1", **one}),
            "profile": (("point", "node", "state"), self.profiles,
                        {"long_name": "states at the collocation nodes along one period",
                         "comment": per_state}),
            "mesh": (("point", "mesh_point"), self.mesh,
                     {"long_name": "collocation mesh in time over one period, as a fraction of it",
                      **one}),
            "uncertain": ("point", self.uncertain.astype(np.int8),
                          {"long_name": "stability label uncertain",
                           "flag_values": np.array([0, 1], np.int8),
                           "flag_meanings": "certain uncertain",
                           "comment": "a multiplier within the accuracy margin above the unit circle"}),
            "mesh_error": ("point", self.mesh_error,
                           {"long_name": "largest estimated discretization error, in units of the amplitudes",
                            **one}),
        }
        attrs = {**cf_globals(f"limit-cycle branch of {self.model} in {self.free}"),
                 "model": self.model, "model_hash": self.model_hash, "free": self.free,
                 "ncol": self.ncol, "status": self.status, "message": self.message,
                 "start": self.start, "elapsed": self.elapsed,
                 "special": json.dumps([_special_json(s) for s in self.special]),
                 "mesh_tol": self.mesh_tol, "trivial_tol": self.trivial_tol,
                 "check": json.dumps(self.check), "notes": json.dumps(self.notes),
                 **{f"p_{k}": float(v) for k, v in self.params.items()}}
        # the state names as an auxiliary coordinate: a CF coordinate variable is numeric
        coords = {"state_name": ("state", self.state_names, {"long_name": "state variable"})}
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def save(self, path: str | Path) -> Path:
        """NetCDF (``.nc``) with the model hash and parameters as attributes."""
        path = Path(path)
        if path.suffix != ".nc":
            raise ValueError(f"cycle branch path {path}: suffix must be .nc")
        self.to_dataset().to_netcdf(path, engine="h5netcdf")
        return path

    @classmethod
    def load(cls, path: str | Path) -> CycleBranch:
        from ..nonlinear.file_attrs import read_dataset

        ds = read_dataset(path)
        a = ds.attrs
        special = [SpecialPoint(s["kind"], s["index"], s["parameter"], s["period"],
                                s["amplitudes"], [complex(*m) for m in s["multipliers"]],
                                s["located"]) for s in json.loads(a["special"])]
        names = ds["state_name"] if "state_name" in ds.variables else ds["state"]  # files before CF
        return cls(a["model"], a["model_hash"], a["free"], [str(s) for s in names.values],
                   ds["parameter"].values, ds["period"].values, ds["amplitude"].values,
                   ds["multiplier_real"].values + 1j * ds["multiplier_imag"].values,
                   ds["n_unstable"].values, ds["iterations"].values, ds["trivial_error"].values,
                   ds["profile"].values, ds["mesh"].values, int(a["ncol"]), a["status"],
                   a["message"], a["start"],
                   {k[2:]: float(v) for k, v in a.items() if k.startswith("p_")}, special,
                   float(a["elapsed"]),
                   ds["uncertain"].values.astype(bool) if "uncertain" in ds else None,
                   ds["mesh_error"].values if "mesh_error" in ds else None,
                   float(a.get("mesh_tol", np.nan)), float(a.get("trivial_tol", np.nan)),
                   json.loads(a.get("check", "{}")), json.loads(a.get("notes", "[]")))

    def plot(self, path: str | Path | None = None, states=("psi", "delta"), overlay=None):
        """Bifurcation diagram (:func:`..figures.bifurcation_figures.plot_cycle_branches`)."""
        from ..figures.bifurcation_figures import plot_cycle_branches

        return plot_cycle_branches([self], path, states=states, overlay=overlay)


def _special_json(s: SpecialPoint) -> dict:
    return {"kind": s.kind, "index": s.index, "parameter": s.parameter, "period": s.period,
            "amplitudes": list(map(float, s.amplitudes)),
            "multipliers": [[float(m.real), float(m.imag)] for m in s.multipliers],
            "located": s.located}
