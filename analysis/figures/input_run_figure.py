"""A run with time-varying inputs: the response (psi, delta), the inputs (V, Fz) and, under
them, the frozen-input linear stability margin (``analysis.linear.margin``), with the times
where the margin crosses zero marked in every panel (matplotlib imported lazily)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from .axes import unit_label
from .nonlinear_figures import _finish, _pyplot


def plot_margin(margin, ax=None):
    """Margin [1/s] against time on ``ax`` (new figure if None); unstable stretches shaded."""
    if ax is None:
        ax = _pyplot().subplots(figsize=(8, 2.2))[1]
    m = np.where(margin.ok, margin.max_real, np.nan)
    ax.plot(margin.t, m, lw=0.9, color="k")
    ax.axhline(0.0, color="r", lw=0.7)
    ax.fill_between(margin.t, 0.0, m, where=np.nan_to_num(m) > 0, color="r", alpha=0.25,
                    label="linearly unstable (frozen inputs)")
    if len(margin.crossings()):  # drawn in every panel by plot_input_run
        ax.plot([], [], color="r", ls="--", lw=0.7, label="margin crosses zero (every panel)")
    ax.set_ylabel("max Re(lambda) [1/s]", fontsize=8)
    what = f"frozen-input margin, linearization of {margin.model}"
    note = textwrap.fill(f"({margin.note})", 120) if margin.note else ""
    ax.set_title(what + (f"\n{note}" if note else ""), fontsize=8)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")
    return ax


def plot_input_run(result, margin=None, path: str | Path | None = None, title: str | None = None):
    """psi, delta, V, Fz against time and the margin below (if given); returns the figure."""
    plt = _pyplot()
    inputs = result.input_values()
    units = result.units()
    rows = [(f"{n} [{units[n]}]", result.state(n)) for n in ("psi", "delta") if n in result.state_names]
    order = [n for n in ("V", "Fz") if n in inputs] + [n for n in inputs if n not in ("V", "Fz")]
    rows += [("Fz [kN]", inputs[n] / 1e3) if n == "Fz" else (unit_label(n), inputs[n]) for n in order]
    n = len(rows) + (margin is not None)
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.6 * n + 0.8), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for ax, (label, y) in zip(axes, rows, strict=False):
        ax.plot(result.t, y, lw=0.6)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    if margin is not None:
        plot_margin(margin, axes[-1])
        crossings = margin.crossings()
        for ax in axes:
            for tc in crossings:
                ax.axvline(tc, color="r", ls="--", lw=0.7)
    axes[-1].set_xlabel("time [s]")
    head = title or f"{result.model} under time-varying inputs: status {result.status}"
    if result.status != "ok" and result.message:
        head += f" ({result.message})"
    axes[0].set_title(head, fontsize=9)
    return _finish(fig, path)
