"""Jacobian-based sensitivity of the critical eigenvalue and of the stability boundary.

For a simple eigenvalue lambda of J = f_x(x*(p), p) with right vector v and left vector u
(u^T v = 1): d lambda/dp_k = u^T (dJ/dp_k) v, with the total derivative
dJ/dp_k = f_xp[:, :, k] + (d f_x/dx)[dx*/dp_k] and dx*/dp = -f_x^-1 f_p. f_xp is the
generated second derivative (never finite-differenced). The equilibrium-shift term is zero
for the 5th-order and Somieski models (x* = 0 for every p); where x* moves (9th-order static
stroke) it is the generated directional second derivative ``jac_x_dir`` along dx*/dp_k.

On the boundary Re lambda(p1, p2_crit(p), p) = 0, so by the implicit function theorem
d p2_crit/dp_k = -(d Re lambda/dp_k) / (d Re lambda/dp2); reported raw [SI] and normalized
as the elasticity (p_k / p2_crit) d p2_crit/dp_k [-].
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...model.parameters import ParameterError
from .boundary import DEFAULT_RTOL, STABLE, UNSTABLE, parameter_index, stability_boundary
from .eigen import sorted_eig
from .equilibrium import equilibrium_shift, solve_equilibrium


def total_jacobian_derivative(model, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """dJ/dp [n, n, np] including the equilibrium shift (see module docstring)."""
    dJ = model.jac_xp(x, p)
    shift = equilibrium_shift(model, x, p)
    for k in np.flatnonzero(np.any(shift != 0, axis=0)):
        dJ[:, :, k] += model.jac_x_dir(x, p, shift[:, k])
    return dJ


def eigenvalue_gradient(model, p: Sequence[float], x: Sequence[float] | None = None,
                        target: complex | None = None) -> tuple[complex, np.ndarray]:
    """(lambda, d lambda/dp [np] complex) for the eigenvalue nearest ``target``.

    Default target: the eigenvalue with the largest real part (the critical one); for a
    complex pair the member with Im >= 0 is used. ``x`` defaults to the solved equilibrium.
    """
    p = np.asarray(p, dtype=float)
    x = solve_equilibrium(model, p) if x is None else np.asarray(x, dtype=float)
    lam, V, U = sorted_eig(model.jac_x(x, p))
    if target is None:
        top = np.flatnonzero(np.isclose(lam.real, lam[0].real, rtol=1e-12, atol=0))
        k = top[np.argmax(lam[top].imag)]
    else:
        k = int(np.argmin(np.abs(lam - target)))
    dlam = np.einsum("i,ijk,j->k", U[k], total_jacobian_derivative(model, x, p), V[:, k])
    return complex(lam[k]), dlam


@dataclass
class SensitivityResult:
    """Sensitivity of the boundary locate_crit(along) to every parameter of interest."""

    model: str
    along: str
    locate: str
    values: np.ndarray  # along values [SI], rows
    critical: np.ndarray  # locate_crit per row [SI] (NaN: no loss of stability in range)
    frequency_hz: np.ndarray
    mode: list[str]
    names: list[str]  # parameters, columns
    param_values: np.ndarray  # [rows, cols] values at each boundary point
    derivative: np.ndarray  # d locate_crit / dp [SI ratio], [rows, cols]
    d_real: np.ndarray  # d Re(lambda) / dp at the boundary point [1/s per SI unit]
    locate_range: tuple[float, float] | None = None  # searched interval of ``locate`` [SI]
    status: list[str] = field(default_factory=list)  # per row: "crossing", STABLE or UNSTABLE

    def no_crossing(self) -> list[tuple[float, str]]:
        """(along value, STABLE or UNSTABLE) of the rows without a boundary point."""
        status = self.status or [m if m in (STABLE, UNSTABLE) else "no crossing in range"
                                 for m in self.mode]
        return [(float(v), st) for v, st, c in zip(self.values, status, self.critical, strict=True)
                if np.isnan(c)]

    def no_crossing_text(self) -> str:
        """'no crossing in range' with the searched interval and the values it concerns."""
        rng = (f" [{self.locate_range[0]:g}, {self.locate_range[1]:g}]"
               if self.locate_range is not None else "")
        missing = self.no_crossing()
        kinds = sorted({st for _, st in missing})
        where = (f"for any value of {self.along}" if len(missing) == len(self.values)
                 else f"at {self.along} = " + ", ".join(f"{v:g}" for v, _ in missing))
        return f"no crossing in range: no {self.locate}_crit in{rng} {where} ({' / '.join(kinds)})"

    @property
    def normalized(self) -> np.ndarray:
        """(p / locate_crit) d locate_crit / dp [-] (0 where p = 0)."""
        return self.param_values * self.derivative / self.critical[:, None]

    def ranking(self, at: float | None = None) -> list[tuple[str, float, float, float]]:
        """(name, signed score, min, max) sorted by |score| decreasing, design parameters only.

        score: normalized sensitivity at the swept value ``at`` (one of ``values``, else a
        ValueError: a ranking is only given where it was computed; empty if that row has no
        boundary point), or (default) its mean over all rows with a boundary point; min/max
        over those rows. The swept parameter ``along`` is an operating condition: never
        ranked (see :meth:`table`).
        """
        return [r for r in self._scores(at) if r[0] != self.along]

    def row_of(self, at: float) -> int:
        """Index of the row computed at ``along`` = ``at`` (ValueError if there is none)."""
        hits = np.flatnonzero(np.isclose(self.values, at, rtol=1e-12, atol=0.0))
        if not hits.size:
            shown = ", ".join(f"{v:g}" for v in self.values[:12]) + (" ..." if self.values.size > 12 else "")
            raise ValueError(f"at = {at:g} is not one of the swept values of {self.along} ({shown}): the "
                             f"sensitivity was not computed there; include it in the values")
        return int(hits[0])

    def _scores(self, at: float | None = None) -> list[tuple[str, float, float, float]]:
        ok = ~np.isnan(self.critical)
        norm = self.normalized[ok]
        if at is not None:
            i = self.row_of(at)
            if not ok[i]:
                return []
            score = self.normalized[i]
        elif not ok.any():
            return []
        else:
            score = norm.mean(axis=0)
        rows = [(n, float(s), float(lo), float(hi))
                for n, s, lo, hi in zip(self.names, score, norm.min(0), norm.max(0), strict=True)]
        return sorted(rows, key=lambda r: -abs(r[1]))

    def table(self, at: float | None = None) -> str:
        """The ranked (tornado) table as text."""
        where = f"at {self.along} = {at:g}" if at is not None else f"mean over {self.along}"
        scores = self._scores(at)
        if not scores:
            return self._empty_text(at)
        ranked = [r for r in scores if r[0] != self.along]
        lines = [f"normalized sensitivity (p/{self.locate}_crit) d{self.locate}_crit/dp, {where}",
                 f"{'rank':>4}  {'parameter':<12}{'score':>12}{'min':>12}{'max':>12}"]
        for i, (n, s, lo, hi) in enumerate(ranked, 1):
            lines.append(f"{i:>4}  {n:<12}{s:>12.4g}{lo:>12.4g}{hi:>12.4g}")
        for n, s, lo, hi in scores:
            if n == self.along:
                lines.append(f"{'-':>4}  {n:<12}{s:>12.4g}{lo:>12.4g}{hi:>12.4g}  "
                             "(swept operating condition, not ranked)")
        if not ranked:
            lines.append(self._empty_text(at))
        if self.no_crossing():
            lines.append(self.no_crossing_text())
        return "\n".join(lines)

    def save(self, out_dir: str | Path) -> Path:
        """``sensitivity.csv`` (long: one row per along value and parameter) + ``tornado.csv``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        path = out / "sensitivity.csv"
        crit = f"{self.locate}_crit"
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([self.along, crit, "frequency_Hz", "mode", "parameter", "value",
                        f"d{crit}_dp", "normalized", "dRe_lambda_dp"])
            for i, v in enumerate(self.values):
                for j, n in enumerate(self.names):
                    w.writerow([repr(float(v)), repr(float(self.critical[i])),
                                repr(float(self.frequency_hz[i])), self.mode[i], n,
                                repr(float(self.param_values[i, j])), repr(float(self.derivative[i, j])),
                                repr(float(self.normalized[i, j])), repr(float(self.d_real[i, j]))])
        with open(out / "tornado.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["rank", "parameter", "mean_normalized", "min_normalized", "max_normalized"])
            ranked = self.ranking()
            for k, row in enumerate(ranked, 1):
                w.writerow([k, *row])
            if not ranked:
                w.writerow(["", "no crossing in range", "", "", ""])
        return path

    @classmethod
    def load(cls, path: str | Path, model: str = "") -> SensitivityResult:
        """Read a ``sensitivity.csv`` written by :meth:`save`."""
        with open(path) as fh:
            r = csv.reader(fh)
            head = next(r)
            rows = list(r)
        along, locate = head[0], head[1].removesuffix("_crit")
        names = list(dict.fromkeys(row[4] for row in rows))
        k = len(names)
        first = rows[::k]

        def col(j):
            return np.array([float(row[j]) for row in rows]).reshape(-1, k)

        return cls(model, along, locate, np.array([float(r[0]) for r in first]),
                   np.array([float(r[1]) for r in first]), np.array([float(r[2]) for r in first]),
                   [r[3] for r in first], names, col(5), col(6), col(8))

    def _empty_text(self, at: float | None = None) -> str:
        """Why there is nothing to rank (at ``at``, or anywhere)."""
        if at is not None and np.isnan(self.critical[self.row_of(at)]):
            rng = (f" [{self.locate_range[0]:g}, {self.locate_range[1]:g}]"
                   if self.locate_range is not None else "")
            status = dict(self.no_crossing()).get(float(self.values[self.row_of(at)]), "")
            return (f"no crossing in range: no {self.locate}_crit in{rng} at {self.along} = {at:g}"
                    f"{f' ({status})' if status else ''}: nothing to rank there")
        if np.isnan(self.critical).all():
            return self.no_crossing_text()
        return (f"no design parameter to rank ({self.along} is the swept operating condition; name "
                f"others in params_of_interest / --params-of-interest)")

    def plot_along(self, ax=None, top: int = 8):
        """Normalized sensitivity of the ``top`` ranked parameters versus ``along``."""
        from ..figures.axes import new_axes, set_param_axis

        ax = ax if ax is not None else new_axes()
        ranked = self.ranking()[:top]
        for name, *_ in ranked:
            ax.plot(self.values, self.normalized[:, self.names.index(name)], label=name)
        ax.axhline(0.0, color="k", lw=0.5)
        set_param_axis(ax, "x", self.along)
        ax.set_ylabel(f"(p/{self.locate}_crit) d{self.locate}_crit/dp [-]")
        ax.set_title(f"{self.model}: normalized sensitivity of {self.locate}_crit", fontsize=10)
        if ranked:
            ax.legend(fontsize=8, ncols=4, loc="upper center", bbox_to_anchor=(0.5, -0.13),
                      frameon=False)
        else:
            ax.text(0.5, 0.5, self._empty_text(), ha="center", va="center", wrap=True,
                    transform=ax.transAxes)
        return ax

    def plot_tornado(self, ax=None, at: float | None = None, top: int = 12):
        """Tornado chart: ranked scores as bars, min..max over ``along`` as whiskers.

        Blue bar: increasing the parameter raises ``locate``_crit; orange: lowers it (for a
        loss of stability as ``locate`` grows, e.g. Fz, blue enlarges the stable region).
        The swept and located parameters are operating conditions, not ranked.
        """
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        from ..figures.axes import new_axes

        ax = ax if ax is not None else new_axes()
        rows = self.ranking(at)[:top][::-1]
        if not rows:
            ax.text(0.5, 0.5, self._empty_text(at), ha="center", va="center", wrap=True,
                    transform=ax.transAxes)
            ax.set_axis_off()
            return ax
        names, score, lo, hi = zip(*rows, strict=True)
        y = np.arange(len(rows))
        ax.barh(y, score, color=["tab:blue" if s >= 0 else "tab:orange" for s in score])
        ax.hlines(y, lo, hi, color="k", lw=1)
        ax.set_yticks(y, names)
        ax.axvline(0.0, color="k", lw=0.5)
        where = (f"at {self.along} = {at:g}" if at is not None
                 else f"mean over {self.along} (bars), range (lines)")
        crit = f"{self.locate}_crit"
        ax.set_xlabel(f"(p/{crit}) d{crit}/dp [-]: % change of {crit} per % change of p")
        ax.set_title(f"{self.model}: ranked sensitivity, {where}\n{self.along} (swept) and "
                     f"{self.locate} (located) are operating conditions, not ranked", fontsize=9)
        ax.legend(handles=[Patch(color="tab:blue", label=f"p up: {crit} up"),
                           Patch(color="tab:orange", label=f"p up: {crit} down"),
                           Line2D([], [], color="k", lw=1, label=f"min..max over {self.along}")],
                  loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=3, fontsize=8,
                  frameon=False)
        return ax


def boundary_sensitivity(model, values: Sequence[float], along: str = "V", locate: str = "Fz",
                         p: Sequence[float] | None = None, params_of_interest: Sequence[str] | None = None,
                         rtol: float = DEFAULT_RTOL, **boundary_kw) -> SensitivityResult:
    """d locate_crit/dp along ``values`` of ``along`` at the first loss of stability.

    Default parameters of interest: all but ``along`` and ``locate`` (operating conditions,
    not design parameters). ``along`` may be named explicitly (its derivative is the slope of
    the boundary); it is then kept in the data but not ranked. Naming ``locate`` is a
    ParameterError. Rows without a crossing in range are NaN, with mode STABLE / UNSTABLE.
    """
    p = model.param_vector() if p is None else np.asarray(p, dtype=float)
    i_locate = parameter_index(model, locate, "locate")
    names = [n for n in model.param_names if n not in (along, locate)] \
        if params_of_interest is None else list(params_of_interest)
    for n in names:
        if n == locate:
            raise ParameterError(f"parameter of interest {n!r} is the located parameter itself")
        parameter_index(model, n, "parameter of interest")
    cols = [model.param_names.index(n) for n in names]
    res = stability_boundary(model, values, along=along, locate=locate, p=p, rtol=rtol, **boundary_kw)
    rows, k = len(res.values), len(cols)
    crit, freq = res.critical(), np.full(rows, np.nan)
    pv, der, dre = np.full((rows, k), np.nan), np.full((rows, k), np.nan), np.full((rows, k), np.nan)
    modes = [st if st in (STABLE, UNSTABLE) else "none" for st in res.status]
    i_along = model.param_names.index(along)
    for i, c in enumerate(res.critical_crossings()):
        if c is None:
            continue
        q = p.copy()
        q[i_along], q[i_locate] = c.along, c.value
        _, dlam = eigenvalue_gradient(model, q, target=c.eigenvalue)
        dre[i] = dlam.real[cols]
        der[i] = -dlam.real[cols] / dlam.real[i_locate]
        pv[i] = q[cols]
        freq[i], modes[i] = c.frequency_hz, c.mode
    return SensitivityResult(model.name, along, locate, res.values, crit, freq, modes, names, pv, der,
                             dre, res.locate_range, list(res.status))
