"""The seed's Case-1 charts (Figs. 8-10 and a heat map) and the plotting helpers they share.

``make_charts(out_dir, model="linear5", quick=False)`` writes PNGs for the baseline set:
Fig. 8 (Fz_crit vs V with stable/unstable regions and the crossing modes), Fig. 9 (k_psi
and c_psi variations), Fig. 10 (rake phi and caster e variations) and the heat map of the
largest real part. Matplotlib is imported only inside the functions (``Figure`` objects,
no pyplot state), so the numerics never load it.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...model.parameters import ParameterError, specs_of
from ..linear.boundary import BoundaryResult, stability_boundary, stability_grid
from .axes import new_axes, param_unit

#: Figs. 9-10: baseline multipliers of the varied parameters (the paper gives no values)
VARIATION_FACTORS: dict[str, tuple[float, ...]] = {
    "k_psi": (0.5, 0.75, 1.0, 1.5, 2.0),
    "c_psi": (0.5, 0.75, 1.0, 1.25, 1.5),
    "phi": (0.5, 0.75, 1.0, 1.25, 1.5),
    "e": (0.5, 0.75, 1.0, 1.25, 1.5),
}
#: parameters the charts need: Fz vs V (Fig. 8) and the varied ones (Figs. 9-10)
CHART_PARAMETERS = ("V", "Fz", *VARIATION_FACTORS)


def check_chart_model(model) -> None:
    """Refuse a model without the charts' parameters (the charts are for the NLG family)."""
    missing = [n for n in CHART_PARAMETERS if n not in model.param_names]
    if missing:
        raise ParameterError(
            f"charts (Figs. 8-10 and the heat map) are defined for the NLG family (parameter "
            f"family 'nlg': linear5, nonlinear5, nonlinear9, coulomb9); model {model.name} "
            f"(family {model.family!r}) lacks {missing}. Use `nlgshimmy boundary` for it, e.g. "
            f"`nlgshimmy boundary --model {model.name} --along Fz --locate V --values 9000 "
            f"--out DIR`")


@dataclass
class BoundaryFamily:
    """Boundaries for several values of one parameter (a design-variation chart)."""

    vary: str
    vary_values: np.ndarray
    results: list[BoundaryResult]
    family: str | None = None  # parameter family, for the unit of ``vary``

    def plot(self, ax=None):
        ax = ax if ax is not None else new_axes()
        colors = [f"C{i}" for i in range(len(self.results))]
        unit = param_unit(self.vary, self.family)
        for v, r, col in zip(self.vary_values, self.results, colors, strict=True):
            r.plot(ax, label=f"{self.vary} = {v:.4g} {unit}".rstrip(), shade=False,
                   annotate=False, color=col)
        ax.legend(fontsize=8, loc="best")
        return ax

    def save(self, out_dir: str | Path) -> list[Path]:
        return [r.save(out_dir, stem=f"boundary_{self.vary}_{v:.6g}")
                for v, r in zip(self.vary_values, self.results, strict=True)]


def boundary_family(model, vary: str, vary_values: Sequence[float], values: Sequence[float],
                    p: Sequence[float] | None = None, **kwargs) -> BoundaryFamily:
    """``stability_boundary`` for each value of parameter ``vary`` (others at ``p``)."""
    from ..linear.boundary import check_values, parameter_index

    p = model.param_vector() if p is None else np.asarray(p, dtype=float)
    i = parameter_index(model, vary, "varied")
    vary_values = check_values(model, vary, vary_values)
    results = []
    for v in vary_values:
        q = p.copy()
        q[i] = v
        results.append(stability_boundary(model, values, p=q, **kwargs))
    return BoundaryFamily(vary, vary_values, results, model.family)


def _runs(values: np.ndarray) -> str:
    """'2-4, 96-100' for sorted values, joining neighbours of the sweep into runs."""
    return ", ".join(f"{a:.3g}" if a == b else f"{a:.3g}-{b:.3g}" for a, b in values)


def curve_ends_text(fam: BoundaryFamily) -> str:
    """Where the curves of ``fam`` start and stop and why: for each curve with values of P1
    without a crossing, the status there (e.g. 'stable in range') and those values."""
    parts = []
    for v, r in zip(fam.vary_values, fam.results, strict=True):
        crit = r.critical()
        gaps: dict[str, list[tuple[float, float]]] = {}
        for i in np.flatnonzero(~np.isfinite(crit)):
            runs = gaps.setdefault(r.status[i], [])
            if runs and i > 0 and not np.isfinite(crit[i - 1]) and r.status[i - 1] == r.status[i]:
                runs[-1] = (runs[-1][0], float(r.values[i]))
            else:
                runs.append((float(r.values[i]), float(r.values[i])))
        if gaps:
            along = fam.results[0].along
            where = "; ".join(f"{status} at {along} = {_runs(runs)} {param_unit(along, fam.family)}".rstrip()
                              for status, runs in gaps.items())
            parts.append(f"{fam.vary} = {v:.4g}: {where}")
    return "; ".join(parts) if parts else "every curve has a crossing at every value"


def _save(ax, path: Path, title: str) -> Path:
    ax.set_title(title, fontsize=10)
    ax.figure.savefig(path, dpi=150)
    return path


def make_charts(out_dir: str | Path, model: str = "linear5", quick: bool = False,
                params: np.ndarray | None = None) -> list[Path]:
    """Write Figs. 8-10 and the heat map of ``model`` into ``out_dir``, around the parameter
    vector ``params`` (the model's order; default: its baseline set, Table 1).

    Only for models with the parameters ``CHART_PARAMETERS`` (the NLG family); any other
    model raises ParameterError before anything is computed or written.
    """
    import nlgshimmy

    m = nlgshimmy.load(model)
    check_chart_model(m)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = m.param_vector() if params is None else np.asarray(params, dtype=float)
    V = np.linspace(2.0, 100.0, 25 if quick else 99)
    paths = []
    base = stability_boundary(m, V, p=p)
    base.save(out, stem="fig8_boundary")
    ax = base.plot()
    paths.append(_save(ax, out / "fig8_boundary.png", f"Fig. 8: linear stability map ({m.name})"))
    for fig, pair in (("fig9", ("k_psi", "c_psi")), ("fig10", ("phi", "e"))):
        from matplotlib.figure import Figure

        f = Figure(figsize=(6.4, 9.0), layout="constrained")
        axes = f.subplots(2, 1)
        for ax, name in zip(axes, pair, strict=True):
            i = m.param_names.index(name)
            fam = boundary_family(m, name, [p[i] * k for k in VARIATION_FACTORS[name]], V, p=p)
            fam.plot(ax)
            unit = specs_of(m.family)[name].unit
            ax.set_title(f"variation of {name} (baseline {p[i]:.4g} {unit})", fontsize=9)
            ax.text(0.0, -0.2, textwrap.fill(f"no crossing in [0, {base.locate_range[1] / 1e3:g} kN] "
                                             f"(curve absent): {curve_ends_text(fam)}", 110),
                    transform=ax.transAxes, fontsize=6.5, va="top")
        caption = (f"curves: critical Fz (lowest loss of stability as Fz grows) at {V.size} velocities "
                   f"V = {V[0]:g}-{V[-1]:g} m/s, drawn where it lies in "
                   f"[0, {base.locate_range[1] / 1e3:g} kN]")
        f.suptitle(f"{'Fig. 9' if fig == 'fig9' else 'Fig. 10'}: boundary sensitivity ({m.name})\n"
                   + textwrap.fill(caption, 90), fontsize=9)
        path = out / f"{fig}_{'_'.join(pair)}.png"
        f.savefig(path, dpi=150)
        paths.append(path)
    Fz = np.linspace(0.0, base.locate_range[1], 41 if quick else 161)
    grid = stability_grid(m, V, Fz, p=p)
    grid.save(out / "heatmap_grid.csv")
    paths.append(_save(grid.plot(boundary=base), out / "heatmap_max_real.png",
                       f"{m.name}: largest real part over V x Fz"))
    return paths
