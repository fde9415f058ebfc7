"""The paper's nonlinear figures, drawn from saved results (matplotlib imported lazily).

* :func:`plot_time_history`: psi, delta (beta, eta) against time (Figs 12-14 bottom);
* :func:`plot_amplitude_surfaces`: 3-D surfaces and top views of psi and delta amplitude (Fig 11);
* :func:`plot_region_boundaries`: stable / rotational-dominant boundaries of several maps with
  the linear boundary (Figs 12-14 top, Fig 15);
* :func:`plot_rotational_comparison`: psi of two models over the first seconds (Fig 14 bottom);
* :func:`plot_amplitude_vs_velocity`: amplitudes against V for several models (Fig 7 style);
* :func:`plot_attractor_map`: per point, the paper's single-start class beside the set of
  distinct attractors a multi-start map found (multistable points marked).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..nonlinear.metrics import NO_SHIMMY, ONSET

_UNITS = {"psi": "rad", "delta": "rad", "beta": "rad", "eta": "m", "lambda": "m"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, path):
    if path is not None:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        _pyplot().close(fig)
    return fig


#: states plotted as the change from their start value (the static equilibrium), scaled
_OFFSET_SCALE = {"beta": (1e3, "mrad"), "eta": (1e3, "mm")}


def plot_time_history(result, path: str | Path | None = None, states=("psi", "delta", "beta", "eta"),
                      axes=None, label: str | None = None):
    """One panel per named state the result has (others skipped); returns the figure."""
    plt = _pyplot()
    names = [s for s in states if s in result.state_names]
    if axes is None:
        fig, axes = plt.subplots(len(names), 1, figsize=(8, 1.9 * len(names) + 0.6), sharex=True,
                                 squeeze=False)
        axes = axes[:, 0]
    else:
        axes = np.atleast_1d(axes)
        fig = axes[0].figure
    for ax, name in zip(axes, names, strict=False):
        y = np.asarray(result.state(name), dtype=float)
        if name in _OFFSET_SCALE and y.size:  # beta, eta in mrad / mm
            scale, unit = _OFFSET_SCALE[name]
            if abs(y[0]) > np.ptp(y):  # sitting at a static value: show the motion about it
                ax.plot(result.t, (y - y[0]) * scale, lw=0.7, label=label)
                ax.set_ylabel(f"{name} - {y[0] * scale:.4g} [{unit}]", fontsize=8)
            else:  # e.g. the paper's start: the stroke itself moves from the extended strut
                ax.plot(result.t, y * scale, lw=0.7, label=label)
                ax.set_ylabel(f"{name} [{unit}]")
        else:
            ax.plot(result.t, y, lw=0.7, label=label)
            ax.set_ylabel(f"{name} [{_UNITS.get(name, '')}]")
        ax.grid(alpha=0.3)
    axes[len(names) - 1].set_xlabel("time [s]")
    title = f"{result.model}: status {result.status}"
    if result.p is not None and "V" in result.param_names:
        pv = dict(zip(result.param_names, result.p, strict=True))
        title += f", V = {pv['V']:.4g} m/s, Fz = {pv['Fz'] / 1e3:.4g} kN"
    axes[0].set_title(title, fontsize=9)
    return _finish(fig, path)


def _grid(shimmy_map, var: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ds = shimmy_map.dataset
    return ds["V"].values, ds["Fz"].values, ds[var].values


#: colour map of the amplitude figures: perceptually uniform, readable in grey scale
AMPLITUDE_CMAP = "viridis"


def plot_amplitude_surfaces(shimmy_map, path: str | Path | None = None, title: str = ""):
    """Fig 11: top views (top row) and 3-D surfaces (bottom row) of psi and delta amplitude.

    Each amplitude's top view and surface share one colour map (:data:`AMPLITUDE_CMAP`) and one
    norm, so a colour means the same amplitude in both (the colour bar holds for both). The
    top views' cells cover exactly the grid's range (:func:`.axes.cell_edges`). ``title``
    replaces the default "shimmy amplitudes, <model> (...)"."""
    from matplotlib.colors import Normalize

    from .axes import cell_edges

    plt = _pyplot()
    fig = plt.figure(figsize=(11, 8.5), layout="constrained")
    for col, (var, what) in enumerate((("psi_amp", "rotational amplitude psi [rad]"),
                                       ("delta_amp", "lateral amplitude delta [rad]"))):
        V, F, A = _grid(shimmy_map, var)
        Z = np.ma.masked_invalid(A.T)  # diverged / failed points are left blank
        finite = A[np.isfinite(A)]
        norm = Normalize(*(float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
        ax = fig.add_subplot(2, 2, 1 + col)
        mesh = ax.pcolormesh(cell_edges(V), cell_edges(F / 1e3), Z, shading="flat", cmap=AMPLITUDE_CMAP,
                             norm=norm)
        ax.set(xlabel="V [m/s]", ylabel="Fz [kN]", title=f"{what}: top view")
        ax3 = fig.add_subplot(2, 2, 3 + col, projection="3d")
        VV, FF = np.meshgrid(V, F / 1e3)
        ax3.plot_surface(VV, FF, np.where(np.isfinite(A.T), A.T, np.nan), cmap=AMPLITUDE_CMAP, norm=norm,
                         linewidth=0)
        ax3.set(xlabel="V [m/s]", ylabel="Fz [kN]", zlabel=what.split(" ")[-1])
        ax3.set_title(f"{what}: 3-D (same colours)", fontsize=9)
        fig.colorbar(mesh, ax=[ax, ax3], label=f"{var} {what.split(' ')[-1]}", shrink=0.8)
    sim = simulation_attrs(shimmy_map.dataset)
    fig.suptitle(title or f"shimmy amplitudes, {shimmy_map.model} "
                          f"({sim.get('t_end', '?')} s, psi0 = {sim.get('psi0', '?')} rad)")
    if path is not None:  # the shared colour bars need the figure's own layout, not tight_layout
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


def simulation_attrs(dataset) -> dict:
    """The simulation options of a map file: the flat ``sim_*`` attributes, or the JSON
    ``simulation_options`` attribute of files written before them."""
    from ..nonlinear.file_attrs import options_from_attrs

    return options_from_attrs(dataset.attrs, "sim")


def region_mask(shimmy_map, region: str) -> np.ndarray:
    """1.0 where a point is in ``region``, else 0: "stable", "unstable", "onset",
    "multistable" or a class name.

    "stable" is the no-shimmy region: classes ``stable`` and ``decaying`` (above the stable
    amplitude but clearly decaying at t_end, :data:`~.metrics.NO_SHIMMY`); "unstable" is the rest
    (``growing``, ``onset``, shimmy, diverged, failed); "onset" the responses that are neither
    no-shimmy nor a settled shimmy (``growing``, ``onset``: :data:`~.metrics.ONSET`);
    "multistable" the points where a multi-start map found more than one attractor (none in a
    single-start map). The classes are the map's own start's (the paper's psi0)."""
    if region == "multistable":
        return shimmy_map.multistable().astype(float)
    lab = shimmy_map.labels()
    no_shimmy = np.isin(lab, NO_SHIMMY)
    if region == "stable":
        return no_shimmy.astype(float)
    if region == "unstable":
        return (~no_shimmy).astype(float)
    if region == "onset":
        return np.isin(lab, ONSET).astype(float)
    return (lab == region).astype(float)


#: hatches of the rotational-dominant regions (inside their dashed outlines), one per map of a
#: figure, so that overlapping regions of two maps show both (a shared pattern would hide one)
ROTATIONAL_HATCHES = ("\\\\", "||", "--", "++")


def _draw_boundary(ax, shimmy_map, region: str, color, style, lw: float = 1.6, zorder: float = 2.0,
                   shade: float = 0.0, hatch: str | None = None) -> bool:
    """The boundary of ``region`` (0.5 level of its mask); with ``shade`` > 0 the inside is
    filled in ``color`` at that opacity, with ``hatch`` it is hatched in ``color``. False if
    the region is empty (nothing drawn)."""
    V, F, _ = _grid(shimmy_map, "psi_amp")
    mask = region_mask(shimmy_map, region)
    if not (0 < mask.sum() and V.size > 1 and F.size > 1):
        return False
    if shade > 0:
        ax.contourf(V, F / 1e3, mask.T, levels=[0.5, 1.5], colors=[color], alpha=shade, zorder=zorder - 1)
    if hatch:
        cs = ax.contourf(V, F / 1e3, mask.T, levels=[0.5, 1.5], colors="none", hatches=[hatch],
                         zorder=zorder - 0.5)
        cs.set_edgecolor(color)
        cs.set_linewidth(0)
    if mask.sum() < mask.size:
        ax.contour(V, F / 1e3, mask.T, levels=[0.5], colors=[color], linestyles=[style], linewidths=lw,
                   zorder=zorder)
    return True


def _region_handles(color, shade: float, hatch: str, lw: float = 1.6) -> tuple[tuple, tuple]:
    """Legend handles (drawn as the figure draws them) of a map's stable region (fill and solid
    outline) and rotational-dominant region (hatch and dashed outline)."""
    import matplotlib.patches as mpatches
    from matplotlib.lines import Line2D

    stable = (mpatches.Patch(facecolor=color, alpha=shade, lw=0),
              Line2D([], [], color=color, ls="solid", lw=lw))
    rotational = (mpatches.Patch(fill=False, hatch=hatch, edgecolor=color, lw=0),
                  Line2D([], [], color=color, ls="dashed", lw=lw))
    return stable, rotational


#: hatch patterns of the regions drawn as hatched areas (not shimmy classes, or multistable)
REGION_HATCH = {"onset": "..", "multistable": "///"}


def _hatch_cells(ax, V: np.ndarray, F: np.ndarray, mask: np.ndarray, hatch: str, color,
                 zorder: float = 1.5) -> None:
    """Hatch the grid cell (half a grid step each way; V [m/s], F [N] drawn in kN) of every
    point where ``mask`` [nV, nFz] is True: one cell per point, so a single point stays visible."""
    import matplotlib.patches as mpatches

    dv = np.diff(V).min() / 2 if V.size > 1 else 1.0
    df = np.diff(F).min() / 2e3 if F.size > 1 else 1.0
    for i, j in np.argwhere(mask):
        ax.add_patch(mpatches.Rectangle((V[i] - dv, F[j] / 1e3 - df), 2 * dv, 2 * df, fill=False,
                                        hatch=hatch, edgecolor=color, lw=0, zorder=zorder))


def _draw_hatched(ax, shimmy_map, region: str, color, label: str, zorder: float = 1.5) -> bool:
    """``region`` (:data:`REGION_HATCH`) as a hatched area in ``color`` (around each of its
    grid points, at grid resolution); False (nothing drawn, no legend entry) if it is empty."""
    import matplotlib.patches as mpatches

    V, F, _ = _grid(shimmy_map, "psi_amp")
    mask = region_mask(shimmy_map, region)
    if not mask.any():
        return False
    hatch = REGION_HATCH[region]
    _hatch_cells(ax, V, F, mask > 0, hatch, color, zorder)
    ax.add_patch(mpatches.Rectangle((0, 0), 0, 0, fill=False, hatch=hatch, edgecolor=color, lw=0,
                                    label=label))  # legend entry
    return True


#: opacity of a map's stable-region fill (overlaps of two stay readable and are in the legend)
REGION_SHADE = 0.18


def _draw_map(ax, smap, label: str, color, hatch: str, handles: list, labels: list) -> None:
    """One map's regions on ``ax`` and their legend entries (stable: shaded, solid outline;
    rotational-dominant: hatched with ``hatch``, dashed outline; growing / onset and
    multistable points)."""
    _draw_boundary(ax, smap, "stable", color, "solid", shade=REGION_SHADE)
    rotational = _draw_boundary(ax, smap, "rotational-dominant", color, "dashed", hatch=hatch)
    stable_h, rot_h = _region_handles(color, REGION_SHADE, hatch)
    handles.append(stable_h)
    labels.append(f"{label}: stable (no shimmy), shaded inside the solid line")
    handles.append(rot_h)
    labels.append(f"{label}: rotational-dominant shimmy, hatched inside the dashed line"
                  + ("" if rotational else " (none)"))
    _draw_hatched(ax, smap, "onset", color, f"{label}: growing / onset (not settled, no shimmy class)")
    _draw_no_result(ax, smap, color, label)
    if smap.multi_start:
        n = smap.dataset.sizes["start"]
        _draw_hatched(ax, smap, "multistable", color,
                      f"{label}: multistable ({n} starts: more than one attractor)")


def _draw_no_result(ax, smap, color, label: str) -> bool:
    """The map's diverged and failed points as crosses (they have no amplitude and no region:
    left unmarked they would read as lateral-dominant shimmy); False if it has none."""
    V, F, _ = _grid(smap, "psi_amp")
    i, j = np.nonzero(np.isin(smap.labels(), ("diverged", "failed")))
    if not i.size:
        return False
    ax.plot(V[i], F[j] / 1e3, "x", color=color, ms=5, mew=1.2, zorder=9, ls="none",
            label=f"{label}: diverged / failed (no amplitude)")
    return True


#: the legend's words for what a region figure leaves unmarked (every other class is drawn)
UNMARKED = "not marked in a map's colour: lateral-dominant shimmy of that map"


def _unmarked_handle():
    import matplotlib.patches as mpatches

    return mpatches.Patch(facecolor="white", edgecolor="0.5", lw=0.6)


def plot_region_boundaries(maps: dict, path: str | Path | None = None, linear=None, points=None,
                           split: bool = False, title: str = ""):
    """Figs 12-14 top (split=False) / Fig 15 (split=True): region boundaries of several maps.

    ``maps``: label -> ShimmyMap; ``linear``: (V [m/s], Fz_crit [N]) of the linear boundary, or
    a dict label -> (V, Fz_crit) for several linear boundaries, or None; ``points``: name ->
    (V, Fz) marked on the plot (e.g. A, B, C).

    In each map's colour: its stable (no-shimmy: classes stable and decaying, see
    :func:`region_mask`) region shaded inside a solid line, its rotational-dominant region
    hatched inside a dashed line, the points still growing or at onset (no shimmy class yet)
    dotted, the multistable points of a multi-start map hatched diagonally; the legend shows
    each entry as it is drawn, and where two maps' shadings overlap (their colours mixed) it
    says so. The classes are the map's own start's (the paper's psi0).
    split=False: every map on one axes with the linear boundaries. split=True (sub-cases whose
    outlines nearly coincide): small multiples, one panel per map, each with the first map's
    outlines in thin black for comparison. Boundaries are at grid resolution (the 0.5 level of
    a 0/1 mask between grid points). Legends sit outside the axes.
    """
    import matplotlib.patches as mpatches
    from matplotlib.legend_handler import HandlerTuple
    from matplotlib.lines import Line2D

    plt = _pyplot()
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    first = next(iter(maps.values()))
    V, F, _ = _grid(first, "psi_amp")
    legend_kw = dict(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                     handler_map={tuple: HandlerTuple(ndivide=1, pad=0.0)})  # drawn on top of each other
    if split:
        ncols = 2 if len(maps) > 1 else 1
        nrows = -(-len(maps) // ncols)
        fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols + 3.4, 3.9 * nrows), squeeze=False,
                                 sharex=True, sharey=True)
        ref_label, ref_map = next(iter(maps.items()))
        for k, (ax, (label, smap)) in enumerate(zip(axes.ravel(), maps.items(), strict=False)):
            _draw_map(ax, smap, label, colors[(k + 1) % len(colors)], ROTATIONAL_HATCHES[0], [], [])
            if k > 0:
                _draw_boundary(ax, ref_map, "stable", "k", "solid", lw=0.8, zorder=6)
                _draw_boundary(ax, ref_map, "rotational-dominant", "k", "dashed", lw=0.8, zorder=6)
            ax.set_title(label, fontsize=9)
        # one legend for every panel, in grey (each panel draws it in its own colour)
        stable_h, rot_h = _region_handles("0.35", REGION_SHADE, ROTATIONAL_HATCHES[0])
        grey = dict(fill=False, edgecolor="0.35", lw=0)
        handles = [stable_h, rot_h, mpatches.Patch(hatch=REGION_HATCH["onset"], **grey)]
        labels = ["stable (no shimmy): shaded inside the solid line",
                  "rotational-dominant shimmy: hatched inside the dashed line",
                  "growing / onset (not settled, no shimmy class)"]
        if any(m.multi_start for m in maps.values()):
            handles.append(mpatches.Patch(hatch=REGION_HATCH["multistable"], **grey))
            labels.append("multistable (more than one attractor)")
        handles.append(_unmarked_handle())
        labels.append("not marked: lateral-dominant shimmy")
        if any(np.isin(m.labels(), ("diverged", "failed")).any() for m in maps.values()):
            handles.append(Line2D([], [], ls="none", marker="x", color="0.35", mew=1.2))
            labels.append("diverged / failed (no amplitude)")
        if len(maps) > 1:
            handles += [Line2D([], [], color="k", lw=0.8), Line2D([], [], color="k", ls="dashed", lw=0.8)]
            labels += [f"{ref_label} (other panels, for comparison): stable-region outline",
                       f"{ref_label} (other panels): rotational-dominant outline"]
        for k, ax in enumerate(axes.ravel()):
            if k >= len(maps):
                ax.set_visible(False)
            elif k + ncols >= len(maps):  # the lowest panel of its column: V ticks and label
                ax.xaxis.set_tick_params(labelbottom=True)
                ax.set_xlabel("V [m/s]")
        for ax in axes.ravel()[:len(maps)]:
            ax.set(xlim=(V[0], V[-1]), ylim=(F[0] / 1e3, F[-1] / 1e3))
            ax.grid(alpha=0.3)
        for ax in axes[:, 0]:
            ax.set_ylabel("Fz [kN]")
        axes[0, -1].legend(handles, labels, **legend_kw)
    else:
        fig, ax = plt.subplots(figsize=(9.6, 4.6))
        axes = np.array([[ax]])
        handles, labels = [], []
        fills = []
        for k, (label, smap) in enumerate(maps.items()):
            c = colors[(k + 1) % len(colors)]
            _draw_map(ax, smap, label, c, ROTATIONAL_HATCHES[k % len(ROTATIONAL_HATCHES)], handles, labels)
            fills.append(mpatches.Patch(facecolor=c, alpha=REGION_SHADE, lw=0))
        if len(maps) > 1:
            handles.append(tuple(fills[:2]) if len(maps) == 2 else tuple(fills))
            labels.append("colours mixed where the stable regions overlap: stable in "
                          + (" and ".join(maps) if len(maps) == 2 else "several maps"))
        handles.append(_unmarked_handle())
        labels.append(UNMARKED if len(maps) > 1 else "not marked: lateral-dominant shimmy")
        if linear is not None and not isinstance(linear, dict):
            linear = {"linear model (Case 1)": linear}
        for k, (label, (v_lin, f_lin)) in enumerate((linear or {}).items()):
            ax.plot(v_lin, np.asarray(f_lin) / 1e3, color=colors[0], ls=("dotted", "dashdot")[k % 2],
                    lw=2, label=f"{label}: stable below", zorder=8)
        hl = ax.get_legend_handles_labels()
        ax.set(xlabel="V [m/s]", ylabel="Fz [kN]", xlim=(V[0], V[-1]), ylim=(F[0] / 1e3, F[-1] / 1e3))
        ax.grid(alpha=0.3)
        ax.legend(handles + hl[0], labels + hl[1], **legend_kw)
    for name, pt in (points or {}).items():
        if pt is not None:
            for ax in axes.ravel():
                ax.plot(pt[0], pt[1] / 1e3, "ko", ms=5, zorder=10)
                ax.annotate(name, (pt[0], pt[1] / 1e3), xytext=(4, 4), textcoords="offset points",
                            zorder=10, fontweight="bold")
    fig.suptitle(title or "shimmy region boundaries")
    return _finish(fig, path)


def plot_rotational_comparison(results: dict, path: str | Path | None = None, t_max: float = 4.0,
                               title: str = ""):
    """Fig 14 bottom: psi over the first ``t_max`` seconds for several runs (label -> result);
    the legend names each run's class over its whole run (what the first seconds do not show)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for label, r in results.items():
        keep = r.t <= t_max
        ax.plot(r.t[keep], r.state("psi")[keep], lw=0.8,
                label=f"{label}: {r.metrics().classification} by t = {r.t_stop:g} s")
    ax.set(xlabel="time [s]", ylabel="psi [rad]", title=title or "rotational response")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _finish(fig, path)


def plot_amplitude_vs_velocity(curves: dict, path: str | Path | None = None, title: str = ""):
    """Fig 7 style: psi and delta amplitude against V; ``curves``: label -> (V, psi_amp,
    delta_amp) or (V, psi_amp, delta_amp, settled). Points whose ``settled`` is False (the
    response still growing or decaying at t_end: its amplitude is where it was then, not a
    shimmy or rest amplitude) are drawn as open circles, named in the legend."""
    from matplotlib.lines import Line2D

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    styles = ("-", "--", ":", "-.")
    unsettled = False
    for k, (label, (V, a_psi, a_delta, *rest)) in enumerate(curves.items()):
        open_ = ~np.asarray(rest[0], bool) if rest else np.zeros(np.size(V), bool)
        unsettled |= bool(open_.any())
        for ax, a in zip(axes, (a_psi, a_delta), strict=True):
            line, = ax.plot(V, a, styles[k % 4], label=label)
            a = np.asarray(a, float)
            ax.plot(np.asarray(V)[~open_], a[~open_], "o", ms=3.5, color=line.get_color())
            ax.plot(np.asarray(V)[open_], a[open_], "o", ms=5, mfc="white", color=line.get_color())
    for ax, what in zip(axes, ("rotational amplitude psi [rad]", "lateral amplitude delta [rad]"),
                        strict=True):
        ax.set(xlabel="V [m/s]", ylabel=what)
        ax.grid(alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if unsettled:
            handles.append(Line2D([], [], ls="none", marker="o", ms=5, mfc="white", color="0.3"))
            labels.append("open: not settled at t_end (growing or decaying)")
        ax.legend(handles, labels, fontsize=8)
    fig.suptitle(title or "shimmy amplitude against forward velocity")
    return _finish(fig, path)


def plot_point_histories(results: dict, path: str | Path | None = None,
                         states=("psi", "delta", "beta", "eta"), title: str = ""):
    """Figs 12-14 bottom: one column of time histories per point (name -> SimulationResult,
    or name -> {label: SimulationResult} to overlay several runs at one point, e.g. one per
    attractor of a multistable point; the first is drawn first)."""
    plt = _pyplot()
    runs = {k: (v if isinstance(v, dict) else {None: v}) for k, v in results.items()}
    first = next(iter(next(iter(runs.values())).values()))
    names = [s for s in states if s in first.state_names]
    fig, axes = plt.subplots(len(names), len(runs), figsize=(4.2 * len(runs), 1.8 * len(names) + 1),
                             squeeze=False, sharex=True)
    for col, (point, by_label) in enumerate(runs.items()):
        for label, r in by_label.items():
            plot_time_history(r, None, states=names, axes=axes[:, col], label=label)
        r = next(iter(by_label.values()))
        pv = dict(zip(r.param_names, r.p, strict=True))
        many = len(by_label) > 1
        what = f"{len(by_label)} attractors" if many else r.metrics().classification
        axes[0, col].set_title(f"point {point}: {what}\nV = {pv['V']:.4g} m/s, Fz = {pv['Fz'] / 1e3:.4g} kN",
                               fontsize=9)
        if many:
            axes[0, col].legend(fontsize=7, loc="upper right")
    fig.suptitle(title or f"time histories ({first.model})")
    return _finish(fig, path)


#: colours of the attractor-map classes (sets of several classes get the multistable colours)
_CLASS_COLOURS = {"stable": "#d9d9d9", "decaying": "#f0f0f0", "rotational-dominant": "#e6550d",
                  "lateral-dominant": "#3182bd", "growing": "#fdd0a2", "onset": "#fee6ce",
                  "diverged": "#252525", "failed": "#cb181d", "": "#ffffff"}
_MULTI_COLOURS = ("#756bb1", "#31a354", "#c51b8a", "#8c6d31", "#636363", "#17becf")


def plot_attractor_map(shimmy_map, path: str | Path | None = None, title: str = ""):
    """Left: each point's class from the map's own start (the paper's psi0); right (a
    multi-start map): the set of distinct attractors its starts reached, multistable points
    (more than one) hatched. Returns the figure."""
    import matplotlib.patches as mpatches
    from matplotlib.colors import BoundaryNorm, ListedColormap

    from .axes import cell_edges

    plt = _pyplot()
    V, F, _ = _grid(shimmy_map, "psi_amp")
    panels = [("single start (class)", shimmy_map.labels())]
    if shimmy_map.multi_start:
        panels.append((f"{shimmy_map.dataset.sizes['start']} starts: attractors reached",
                       shimmy_map.attractor_labels()))
    fig, axes = plt.subplots(1, len(panels), figsize=(6.4 * len(panels) + 2.6, 4.8), squeeze=False)
    multi_seen: list[str] = []
    for ax, (what, lab) in zip(axes[0], panels, strict=True):
        names = sorted(set(lab.ravel().tolist()), key=lambda x: (" + " in x, x))
        colours = []
        for n in names:
            if n in _CLASS_COLOURS:
                colours.append(_CLASS_COLOURS[n])
            else:
                if n not in multi_seen:
                    multi_seen.append(n)
                colours.append(_MULTI_COLOURS[multi_seen.index(n) % len(_MULTI_COLOURS)])
        code = np.vectorize(names.index)(lab).astype(float)
        cmap = ListedColormap(colours)
        ax.pcolormesh(cell_edges(V), cell_edges(F / 1e3), code.T, cmap=cmap, shading="flat",
                      norm=BoundaryNorm(np.arange(len(names) + 1) - 0.5, len(names)))
        limits = ax.get_xlim(), ax.get_ylim()
        _hatch_cells(ax, V, F, np.vectorize(lambda x: " + " in x)(lab), "///", "white", 3.0)
        ax.set_xlim(*limits[0])  # the patches must not widen the mesh's extent
        ax.set_ylim(*limits[1])
        counts = {n: int(np.count_nonzero(lab == n)) for n in names}
        handles = [mpatches.Patch(facecolor=c, edgecolor="0.5", hatch="///" if " + " in n else None,
                                  label=f"{n or 'no settled start'} ({counts[n]})")
                   for n, c in zip(names, colours, strict=True)]
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        ax.set(xlabel="V [m/s]", ylabel="Fz [kN]", title=what)
    fig.suptitle(title or f"attractors, {shimmy_map.model}")
    return _finish(fig, path)
