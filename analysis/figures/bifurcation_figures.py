"""Bifurcation diagrams of cycle branches and the stability atlas (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .axes import set_param_axis
from .nonlinear_figures import _finish, _pyplot, region_mask

_MARKERS = {"hopf": ("o", "Hopf"), "LPC": ("s", "fold of cycles (LPC)"),
            "PD": ("D", "period doubling"), "NS": ("^", "torus (NS)")}


#: line style of a run of cycles: stable, unstable, stability uncertain (a multiplier within
#: the accuracy margin above the unit circle: neither label is supported)
_STABILITY_STYLE = {"stable": "-", "unstable": "--", "uncertain": ":"}


def _runs(values: np.ndarray) -> list[tuple[slice, object]]:
    """Maximal index runs of equal ``values``, overlapping by one point (for lines), each with
    its value."""
    out, start = [], 0
    for i in range(1, len(values) + 1):
        if i == len(values) or values[i] != values[start]:
            out.append((slice(start, min(i + 1, len(values))), values[start].item()
                        if isinstance(values[start], np.generic) else values[start]))
            start = i
    return out


def stability_labels(branch) -> np.ndarray:
    """'stable', 'unstable' or 'uncertain' per point of a cycle branch."""
    return np.where(branch.stable, "stable", np.where(branch.uncertain, "uncertain", "unstable"))


def plot_cycle_branches(branches, path: str | Path | None = None, states=("psi", "delta"),
                        overlay=None, title: str = ""):
    """Cycle amplitude of each state against the branches' parameter.

    Stable cycles solid, unstable dashed, cycles of uncertain stability dotted with an open
    diamond each; Hopf, LPC, PD and NS points marked; ``overlay``:
    (parameter values, {state: amplitudes}) of time integrations drawn as crosses.
    """
    plt = _pyplot()
    shown = [s for s in states if s in branches[0].state_names] or branches[0].state_names[:2]
    fig, axes = plt.subplots(len(shown), 1, figsize=(7, 3.2 * len(shown)), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, state in zip(axes[:, 0], shown, strict=True):
        k = branches[0].state_names.index(state)
        for b, br in enumerate(branches):
            c = colors[b % len(colors)]
            amp = br.amplitudes[:, k]
            for sl, label in _runs(stability_labels(br)):
                ax.plot(br.parameter[sl], amp[sl], color=c, ls=_STABILITY_STYLE[label], lw=1.6)
            unc = np.asarray(br.uncertain, dtype=bool)
            ax.plot(br.parameter[unc], amp[unc], "d", color=c, ms=5, mfc="none", ls="none")
            for sp in br.special:
                mk, _ = _MARKERS[sp.kind]
                ax.plot(sp.parameter, sp.amplitudes[k], mk, color="k", ms=6, mfc="none")
        if overlay is not None:
            pv, amps = overlay
            if state in amps:
                ax.plot(pv, amps[state], "x", color="crimson", ms=6, label="time integration")
        ax.plot([], [], "k-", label="stable cycles")
        ax.plot([], [], "k--", label="unstable cycles")
        if any(np.any(br.uncertain) for br in branches):
            ax.plot([], [], "k:d", mfc="none", ms=5,
                    label="stability uncertain (a multiplier within the accuracy margin)")
        kinds = {sp.kind for br in branches for sp in br.special}
        for kind in kinds:
            ax.plot([], [], _MARKERS[kind][0], color="k", mfc="none", label=_MARKERS[kind][1])
        set_param_axis(ax, "x", branches[0].free)
        unit = "rad" if state in ("psi", "delta", "beta") else ""
        ax.set_ylabel(f"{state} amplitude" + (f" [{unit}]" if unit else ""))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title or f"{branches[0].model}: limit cycles")
    return _finish(fig, path)


def plot_fold_curves(curves, path: str | Path | None = None, title: str = ""):
    """Fold-of-cycles curves in their parameter plane (second parameter against the first)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for fc in curves:
        ax.plot(fc.first_values, fc.second_values, "-", lw=1.8, color="tab:red")
        ax.plot(fc.first_values[[0, -1]], fc.second_values[[0, -1]], "o", color="tab:red",
                mfc="none", ms=5)
    set_param_axis(ax, "x", curves[0].first)
    set_param_axis(ax, "y", curves[0].second)
    ax.grid(alpha=0.3)
    ax.set_title(title or f"{curves[0].model}: folds of cycles (ends: {curves[0].status})",
                 fontsize=9)
    return _finish(fig, path)


_REGION_COLORS = {"stable": "#ffffff", "bistable": "#f4a261", "torsional shimmy": "#a8dadc",
                  "lateral shimmy": "#cdb4db", "two stable cycles": "#90be6d",
                  "no stable state found": "#e5e5e5", "not computed": "#ffffff"}


def plot_atlas(atlas, path: str | Path | None = None, title: str = ""):
    """The atlas: region fill, Hopf curves (solid soft, dotted hard; colour by mode), fold
    curves, special points, the verified points (agreeing / disagreeing), the
    time-integration map's stable-region staircase and reference curves."""
    from matplotlib.colors import ListedColormap

    regions = atlas.region_names  # the atlas's labels, without importing the atlas module
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10.5, 5.6))
    cmap = ListedColormap([_REGION_COLORS[r] for r in regions])
    ax.pcolormesh(atlas.v, atlas.fz, atlas.regions.T, cmap=cmap, vmin=-0.5,
                  vmax=len(regions) - 0.5, shading="nearest", alpha=0.8)
    present = set(atlas.labels().ravel().tolist())
    for r in regions:
        if r in present and r != "not computed":
            ax.fill_between([], [], color=_REGION_COLORS[r], label=r, ec="0.6")
    mode_color = {"torsional": "tab:blue", "lateral": "tab:purple"}
    labelled = set()
    for c in atlas.hopf_curves:  # one legend entry per curve (mode), however many pieces
        V, F = np.asarray(c["V"]), np.asarray(c["Fz"])
        hard = np.array([k == "subcritical" for k in c["criticality"]])
        col = mode_color.get(c["mode"], "tab:gray")
        for sl, is_hard in _runs(hard):
            ax.plot(V[sl], F[sl], color=col, lw=2, ls=":" if is_hard else "-")
        if c["mode"] not in labelled:
            ax.plot([], [], color=col, lw=2, label=f"Hopf ({c['mode']}), soft solid / hard dotted")
            labelled.add(c["mode"])
    for k, fc in enumerate(atlas.fold_curves):
        ax.plot(fc["V"], fc["Fz"], color="tab:red", lw=2, ls="-.",
                label="fold of cycles" if k == 0 else None)
    marks = {"generalized Hopf": ("*", "GH"), "double Hopf": ("P", "double Hopf"),
             "zero-Hopf": ("X", "zero-Hopf"), "NS": ("^", "torus (NS) on slices"),
             "LPC": ("s", "LPC on slices"), "PD": ("D", "PD on slices")}
    seen = set()
    for s in atlas.special:
        mk, lab = marks.get(s["kind"], ("o", s["kind"]))
        ax.plot(s["V"], s["Fz"], mk, color="k", ms=7 if mk == "*" else 5, mfc="none",
                label=None if lab in seen else lab, zorder=6)
        seen.add(lab)
    if atlas.shimmy_map is not None:  # the map's no-shimmy region at its grid resolution
        ds = atlas.shimmy_map.dataset
        mask = region_mask(atlas.shimmy_map, "stable")
        if 0 < mask.sum() < mask.size:
            ax.contour(ds["V"].values, ds["Fz"].values, mask.T, levels=[0.5], colors=["0.15"],
                       linewidths=1.4)
        ax.plot([], [], color="0.15", lw=1.4, label="time-integration map: no-shimmy edge")
    checked = np.array(atlas.verification.get("points", []), dtype=float).reshape(-1, 3)
    # colours apart from the regions' fills (a green or orange marker vanished on the green
    # and orange regions); unclipped: sampled points lie on the window's edges too
    for ok, mk, col, lab in ((1.0, "o", "k", "verified: runs agree"),
                             (0.0, "x", "crimson", "verified: runs disagree"),
                             (0.5, "d", "tab:blue", "verified: inconclusive (runs not settled)")):
        sel = checked[checked[:, 2] == ok]
        if sel.size:
            ax.plot(sel[:, 0], sel[:, 1], mk, color=col, ms=6, mew=1.4, mfc="none", ls="none", label=lab,
                    zorder=7, clip_on=False)
    styles = ("--", (0, (5, 1, 1, 1)))
    for k, (label, (V, F)) in enumerate(atlas.references.items()):
        ax.plot(V, F, color="k", lw=1.3, ls=styles[k % 2], label=label)
    ax.set_xlim(atlas.v[0], atlas.v[-1])
    ax.set_ylim(atlas.fz[0], atlas.fz[-1])
    set_param_axis(ax, "x", "V")
    set_param_axis(ax, "y", "Fz")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.9)
    ax.set_title(title or f"{atlas.model}: stability atlas", fontsize=10)
    return _finish(fig, path)
