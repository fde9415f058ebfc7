"""What a reader of the reproduce figures is told: every region of a region figure has a
legend entry (the lateral-dominant region is the one left unmarked; diverged / failed points
are crossed), Fig. 7's points still growing or decaying at t_end are told apart from settled
amplitudes, a time-history panel names the class of its run, and the roll-out figure names
its dashed lines."""

from __future__ import annotations

import numpy as np
import xarray as xr

from nlgshimmy.analysis.figures import nonlinear_figures as nf
from nlgshimmy.analysis.nonlinear.maps import CLASSES, ShimmyMap

CODE = {".": "stable", "R": "rotational-dominant", "L": "lateral-dominant", "g": "growing",
        "x": "diverged"}


def _map(rows: list[str]) -> ShimmyMap:
    """One text row per V (10, 20, ... m/s), one character per Fz (10, 20, ... kN)."""
    lab = np.array([[CLASSES.index(CODE[c]) for c in row] for row in rows], dtype=np.int8)
    amp = np.where(lab == CLASSES.index("stable"), 1e-4, 0.05)
    return ShimmyMap(xr.Dataset({"classification": (("V", "Fz"), lab), "psi_amp": (("V", "Fz"), amp),
                                 "delta_amp": (("V", "Fz"), amp)},
                                coords={"V": 10.0 * np.arange(1, lab.shape[0] + 1),
                                        "Fz": 1e4 * np.arange(1, lab.shape[1] + 1)},
                                attrs={"model": "synthetic"}))


ROWS = ["..RRR", "..RRR", "...gL", "...LL", "..xLL"]


def _texts(legend) -> list[str]:
    return [t.get_text() for t in legend.get_texts()]


def test_region_figures_say_what_is_left_unmarked_and_cross_diverged_points():
    smap = _map(ROWS)
    fig = nf.plot_region_boundaries({"case2": smap})
    ax = fig.axes[0]
    texts = _texts(ax.get_legend())
    assert "not marked: lateral-dominant shimmy" in texts
    assert "case2: diverged / failed (no amplitude)" in texts
    (crosses,) = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert list(zip(crosses.get_xdata(), crosses.get_ydata(), strict=True)) == [(50.0, 30.0)]
    two = _texts(nf.plot_region_boundaries({"a": smap, "b": smap}).axes[0].get_legend())
    assert nf.UNMARKED in two
    split = nf.plot_region_boundaries({"a": smap, "b": _map(["..RRR"] * 5)}, split=True)
    texts = [t for ax in split.axes if ax.get_legend() for t in _texts(ax.get_legend())]
    assert "not marked: lateral-dominant shimmy" in texts and "diverged / failed (no amplitude)" in texts


def test_fig7_draws_points_not_settled_at_t_end_open():
    V = np.array([10.0, 20.0, 30.0])
    settled = np.array([True, False, True])
    fig = nf.plot_amplitude_vs_velocity({"m": (V, [0.1, 0.05, 0.2], [0.0, 0.01, 0.02], settled)})
    for ax in fig.axes:
        open_ = [ln for ln in ax.get_lines() if ln.get_marker() == "o" and ln.get_markerfacecolor() == "white"
                 and ln.get_xdata().size]
        assert [list(ln.get_xdata()) for ln in open_] == [[20.0]]
        assert "open: not settled at t_end (growing or decaying)" in _texts(ax.get_legend())
    plain = nf.plot_amplitude_vs_velocity({"m": (V, [0.1, 0.05, 0.2], [0.0, 0.01, 0.02])})
    assert all(len(_texts(ax.get_legend())) == 1 for ax in plain.axes)  # no note when all settled


def test_time_history_panels_name_the_class_of_their_run(compiled):
    from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate

    m = compiled("nonlinear5")
    r = simulate(m, m.param_vector(V=30.0, Fz=2e4), SimulationOptions(t_end=8.0, window=2.0))
    assert r.metrics().classification == "stable"
    fig = nf.plot_point_histories({"A": r})
    assert fig.axes[0].get_title() == "point A: stable\nV = 30 m/s, Fz = 20 kN"
    fig = nf.plot_rotational_comparison({"Case 2": r}, t_max=1.0)  # Fig. 14 bottom: first seconds
    assert _texts(fig.axes[0].get_legend()) == ["Case 2: stable by t = 8 s"]


def test_rollout_figure_names_its_dashed_lines():
    from nlgshimmy.analysis.figures.input_run_figure import plot_margin
    from nlgshimmy.analysis.linear.margin import MarginTrace

    t = np.linspace(0.0, 10.0, 11)
    m = MarginTrace(t=t, max_real=np.sin(t / 3), frequency_hz=np.ones(11), ok=np.ones(11, bool),
                    model="nonlinear5")
    ax = plot_margin(m)
    assert "margin crosses zero (every panel)" in _texts(ax.get_legend())
