"""The atlas's parts on constructed inputs: naming cycles, joining fold curves (seconds)."""

from __future__ import annotations

import numpy as np
import pytest

from nlgshimmy.analysis.bifurcation import atlas as A
from nlgshimmy.analysis.bifurcation.cycle_result import CycleBranch


def _branch(V, psi, delta, start="Hopf point at V = 20 (torsional, supercritical, l1 = -1e-4)",
            stable=None) -> CycleBranch:
    """A branch of a 2-state model (psi, delta) with the given points (stable unless told)."""
    V = np.asarray(V, dtype=float)
    m = len(V)
    amps = np.column_stack([psi, delta]).astype(float)
    n_unst = np.zeros(m, int) if stable is None else (~np.asarray(stable)).astype(int)
    return CycleBranch("toy", "hash", "V", ["psi", "delta"], V, np.full(m, 0.1), amps,
                       np.ones((m, 2), complex), n_unst, np.ones(m, int), np.zeros(m),
                       np.zeros((m, 5, 2)), np.linspace(0, 1, 5), 4, "bounds", "", start)


def test_each_cycle_is_named_by_its_own_amplitudes():
    """A branch started at a torsional Hopf point whose cycles become lateral-dominant (delta >
    psi) names those cycles lateral (the maps' rule), not after its start."""
    br = _branch([20.0, 30.0, 40.0], [0.02, 0.015, 0.01], [0.01, 0.015, 0.03])
    assert A.cycle_mode(0.02, 0.01) == "torsional" and A.cycle_mode(0.01, 0.03) == "lateral"
    assert A.cycle_mode(0.015, 0.015) == "torsional"  # psi >= delta, as metrics.classify
    assert [m for m, *_ in A.cycles_at([br], 22.0)] == ["torsional"]
    assert [m for m, *_ in A.cycles_at([br], 38.0)] == ["lateral"]
    v = np.array([21.0, 29.0, 31.0, 39.0, 45.0])
    assert A.stable_cycle_modes(br, v) == [(0, "torsional"), (1, "torsional"), (2, "lateral"),
                                           (3, "lateral")]
    # a settled run's mode text uses the same rule
    from nlgshimmy.analysis.nonlinear.metrics import classify
    assert classify(0.01, 0.03) == "lateral-dominant" and classify(0.02, 0.01) == "rotational-dominant"


def test_regions_follow_the_cycles_mode(compiled):
    """nonlinear5 at 150 kN, V 20-40 m/s (straight rolling unstable): a stable branch that
    turns lateral-dominant at 30 m/s gives `torsional shimmy` below and `lateral shimmy` above."""
    m = compiled("nonlinear5")
    p = m.param_vector()
    br = _branch([20.0, 30.0, 40.0], [0.02, 0.015, 0.01], [0.01, 0.015, 0.03])
    v = np.linspace(20.0, 40.0, 21)
    lab = np.array(A.REGIONS, dtype=object)[A.classify(m, p, v, np.array([1.5e5]),
                                                       {1.5e5: [br]})[:, 0]]
    assert set(lab[v < 29.9]) == {"torsional shimmy"} and set(lab[v > 30.1]) == {"lateral shimmy"}


def _fold(V, F, T=0.1, start=None):
    V, F = np.asarray(V, float), np.asarray(F, float)
    return {"V": V, "Fz": F, "period": np.full(len(V), T), "status": ["bounds", "bounds"],
            "mode": "torsional", "start": start or [float(V[0]), float(F[0])], "ends": []}


def test_a_fold_on_a_computed_curve_is_that_curve_by_its_polyline():
    """An LPC between two far-apart points of a fold curve lies on its polyline (within 1 % of
    the window) though 5 % from either point: it is the same fold, not a new curve; a point
    2 % off, or with another period, is not."""
    vr, fr = (5.0, 100.0), (1e4, 2e5)
    fc = _fold([10.0, 20.0], [1e5, 1.2e5])
    assert A._on_fold_curve(fc, 15.0, 1.1e5 + 0.005 * 1.9e5, 0.1, vr, fr)
    assert not A._on_fold_curve(fc, 15.0, 1.1e5 + 0.02 * 1.9e5, 0.1, vr, fr)
    assert not A._on_fold_curve(fc, 15.0, 1.1e5, 0.12, vr, fr)


def test_duplicate_fold_curves_are_dropped_and_said():
    """The same fold curve continued from two slices' LPCs (points 0.1 kN apart, as on
    coulomb9's torsional fold) is kept once, with a note; a distinct curve stays."""
    vr, fr = (5.0, 100.0), (1e4, 2e5)
    V = np.linspace(6.0, 60.0, 30)
    F = 1e5 + 1e3 * (V - 18.0) ** 2 / 10
    a = _fold(V, F, start=[20.0, 96.4e3])
    b = _fold(V[1:-1] + 0.05, F[1:-1] + 100.0, start=[40.0, 165.5e3])
    other = _fold(V, F - 3e4, T=0.06)
    notes: list[str] = []
    kept = A._drop_covered([a, b, other], vr, fr, notes)
    assert kept == [a, other]
    assert len(notes) == 1 and "dropped" in notes[0] and "V = 40" in notes[0]


def test_fold_curve_summary_names_its_ends():
    at = A.StabilityAtlas("toy", "h", {}, np.array([5.0, 100.0]), np.array([1e4, 2e5]),
                          np.zeros((2, 2), int), [], [dict(_fold([6.25, 100.0], [1.24e5, 1.04e5]),
                                                           ends=["stopped at V = 6.25 m/s, Fz = 124 kN: "
                                                                 "the step limit", "V = 100 m/s edge"])],
                          [])
    s = at.summary()
    assert "torsional folds: 2 points" in s and "the step limit" in s and "V = 100 m/s edge" in s


@pytest.mark.parametrize("v", [3.48, 120.0])
def test_lpcs_outside_the_window_start_no_fold_curve(v):
    """An LPC of a branch below the window (the slices search from V = 0.5 m/s) gives no
    one-point 'curve' (coulomb9 had one at V = 3.48 m/s)."""
    from nlgshimmy.analysis.bifurcation.cycle_result import SpecialPoint

    br = _branch([v, v + 1], [0.02, 0.02], [0.01, 0.01])
    s = SpecialPoint("LPC", 0, v, 0.1, [0.02, 0.01])
    assert A._fold_curves(None, [(br, s, 1.5e5)], (5.0, 100.0), (1e4, 2e5), []) == []


def test_a_branch_that_ends_on_the_window_edge_covers_it(compiled):
    """A branch leaving the window ends with a point placed on its edge only to rounding
    (V = 99.99999999999999 for 100 m/s): the edge's grid point has that stable cycle (the
    k_lambda = 3 atlas called (100 m/s, 73.3 kN) `no stable state found` for this alone)."""
    m = compiled("nonlinear5")
    edge = np.nextafter(100.0, 0.0)
    br = _branch([76.25, 90.0, edge], [0.55, 0.5, 0.486], [0.1, 0.1, 0.1])
    assert [mode for mode, *_ in A.cycles_at([br], 100.0)] == ["torsional"]
    assert A.stable_cycle_modes(br, np.array([100.0])) == [(0, "torsional")]
    lab = A.classify(m, m.param_vector(), np.array([95.0, 100.0]), np.array([1.5e5]), {1.5e5: [br]})
    assert [A.REGIONS[k] for k in lab[:, 0]] == ["torsional shimmy"] * 2


def test_a_hopf_branch_whose_start_cycle_is_far_is_traced_from_a_smaller_one(compiled):
    """coulomb9 at Fz = 182.7 kN: the start cycle of 1e-3 rad of the subcritical lateral Hopf
    point (V = 6.814 m/s) converges at V = 0.06 m/s, a one-cycle branch; started with
    1e-4 rad the branch of small unstable cycles is traced from the point down to the
    search range's V = 0.5 m/s, and the note says so."""
    from types import SimpleNamespace

    from nlgshimmy.analysis.bifurcation.cycles import CycleSettings

    m = compiled("coulomb9")
    q = m.param_vector(Fz=np.linspace(1e4, 2e5, 12)[10], V=6.813864480382249)
    hopf = SimpleNamespace(value=6.813864480382249, eigenvalue=1.04e-8 + 106.7529j)
    notes: list[str] = []
    br = A._hopf_branch(m, q, hopf, (0.5, 100.0),
                        CycleSettings(ntst=30, h0=0.05, h_max=0.4, max_steps=40), notes)
    assert len(br) > 10 and br.parameter[0] == pytest.approx(6.814, rel=0.02)
    assert br.parameter.min() == pytest.approx(0.5) and not br.stable[1:].any()
    assert len(notes) == 1 and "hopf_amplitude = 0.0001 rad" in notes[0]


def test_cycles_figure_draws_uncertain_stability_apart_from_unstable():
    """Points of uncertain stability get their own line style, marker and legend entry; an
    unstable point stays dashed, a stable one solid."""
    from nlgshimmy.analysis.figures.bifurcation_figures import plot_cycle_branches, stability_labels

    br = _branch([1.0, 2.0, 3.0, 4.0, 5.0], [0.01] * 5, [0.02] * 5,
                 stable=np.array([True, True, False, False, True]))
    br.uncertain = np.array([False, False, True, False, False])
    br.n_unstable = np.array([0, 0, 0, 1, 0])
    assert list(stability_labels(br)) == ["stable", "stable", "uncertain", "unstable", "stable"]
    fig = plot_cycle_branches([br])
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("uncertain" in t for t in labels)
    styles = {ln.get_linestyle() for ln in ax.lines if len(ln.get_xdata()) > 1}
    assert {"-", "--", ":"} <= styles
    marked = [ln for ln in ax.lines if ln.get_marker() == "d" and len(ln.get_xdata()) == 1]
    assert len(marked) == 1 and marked[0].get_xdata()[0] == 3.0


def test_probe_runs_go_on_only_while_unsettled(compiled, monkeypatch):
    """nonlinear5 at (60.42 m/s, 113.6 kN) from psi0 = 0.95 rad: after 20 s the run is still
    unsettled (growth 0.02 1/s), after 60 s it is on the lateral cycle; the probes' runs
    (maps' tolerances, 20 s first) reach the same cycle as the full tight run (0.4 %), and a start
    that has settled after 20 s is not run on."""
    from nlgshimmy.analysis.bifurcation import settled_runs as S
    from nlgshimmy.analysis.nonlinear.attractors import Start

    m = compiled("nonlinear5")
    p = m.param_vector(V=60.42, Fz=113636.0)
    starts = (Start(0.95), Start(0.0, 0.2))
    (short,) = S.attractors(m, p, starts[:1], S.replace(S.SIM, t_end=20.0))
    assert short.kind == S.UNSETTLED
    full = S.attractors(m, p, starts)
    calls = []  # the runs continued from where they stopped: x0 given
    original = S.simulate_many

    def counted(model, P, options=None, *a, x0=None, **k):
        if x0 is not None:
            calls.extend([1] * len(P))
        return original(model, P, options, *a, x0=x0, **k)

    monkeypatch.setattr(S, "simulate_many", counted)
    probe = S.attractors(m, p, starts, S.PROBE_SIM, first=S.PROBE_FIRST)
    assert [o.kind for o in probe] == [o.kind for o in full] == [S.CYCLE, S.CYCLE]
    for a, b in zip(probe, full, strict=True):  # within the probes' SAME_CYCLE_RTOL (2 %)
        assert a.delta_amp == pytest.approx(b.delta_amp, rel=0.01)
        assert a.psi_amp == pytest.approx(b.psi_amp, rel=0.01)
    assert len(calls) == 1  # only the psi0 start was run on: delta0 = 0.2 had settled


def test_probe_runs_of_several_points_in_lanes_are_the_runs_one_by_one(compiled):
    """The probes' runs of a slice in one batch of SIMD lanes (attractors_at) end exactly
    where each point's own runs end: nonlinear5 at 113.6 kN, 5 m/s (a slowly decaying
    lateral swing, unsettled after 60 s), 20 m/s (a torsional and a lateral cycle) and
    60.42 m/s (a run goes on past 20 s to the lateral cycle)."""
    from nlgshimmy.analysis.bifurcation import settled_runs as S

    m = compiled("nonlinear5")
    P = np.array([m.param_vector(V=v, Fz=113636.0) for v in (5.0, 20.0, 60.42)])
    both = S.attractors_at(m, P, S.LARGE_STARTS, S.PROBE_SIM, first=S.PROBE_FIRST)
    for p, outs in zip(P, both, strict=True):
        alone = S.attractors(m, p, S.LARGE_STARTS, S.PROBE_SIM, first=S.PROBE_FIRST)
        assert [o.kind for o in outs] == [o.kind for o in alone]
        for a, b in zip(outs, alone, strict=True):
            assert np.array_equal(a.x_end, b.x_end) and a.psi_amp == b.psi_amp
    assert [[o.kind for o in outs] for outs in both] == [[S.UNSETTLED] * 2] + [[S.CYCLE] * 2] * 2
    assert both[1][0].psi_amp > 10 * both[1][1].psi_amp  # torsional, lateral


def test_hopf_probes_only_next_to_hard_onsets(compiled):
    """The probes 3 % beside a Hopf point look for a hard onset's large cycle: nonlinear5's
    torsional point at 100 kN (V = 8.017 m/s) is supercritical and gets none; with
    k_lambda = 3 the torsional point at 73.3 kN (V = 11.648 m/s) is subcritical and gets them."""
    from types import SimpleNamespace

    from nlgshimmy.model.parameters import load_parameter_set

    m = compiled("nonlinear5")
    soft = SimpleNamespace(value=8.0173, eigenvalue=complex(0.0, 2 * np.pi * 10.29))
    assert A._soft_onset(m, m.param_vector(Fz=1e5), soft)
    hard = SimpleNamespace(value=11.648, eigenvalue=complex(0.0, 2 * np.pi * 9.94))
    q = m.param_vector(load_parameter_set("seed-table1-klambda3"))
    q[m.param_names.index("Fz")] = 73333.3
    assert not A._soft_onset(m, q, hard)


def test_the_cycles_between_a_hopf_point_and_the_first_cycle_count():
    """nonlinear5 at 79.1 kN: the lateral Hopf point is at V = 9.7646 m/s, the branch's first
    cycle (1e-3 rad) at 9.7986: the grid point V = 9.7739 between them has the small stable
    cycle (the atlas called it `no stable state found`). An end Hopf point likewise."""
    from nlgshimmy.analysis.bifurcation.cycle_result import SpecialPoint

    br = _branch([9.7986, 10.17, 10.85], [9e-4, 3e-3, 5e-3], [9.4e-4, 3.2e-3, 5.2e-3],
                 stable=np.array([True, True, False]))
    br.special = [SpecialPoint("hopf", 0, 9.7646, 0.064, [0.0, 0.0]),
                  SpecialPoint("hopf", 2, 11.2, 0.064, [0.0, 0.0])]
    v = np.array([9.7739, 10.0, 11.0, 11.3])
    assert A.stable_cycle_modes(br, v) == [(0, "lateral"), (1, "lateral")]
    (hit,) = A.cycles_at([br], 11.0, stable=False)  # the unstable end piece, shrinking to 0
    assert hit[0] == "lateral" and 0 < hit[2] < 5.2e-3
    assert A.cycles_at([br], 9.76) == []  # below the Hopf point: no cycle


def test_two_fold_curves_stopped_at_one_place_are_said_to_be_one():
    """coulomb9's lateral fold curve stops at (6.25 m/s, 124.1 kN) coming from V = 100 m/s, and
    its low-V piece from the V = 5 m/s edge stops at (6.32 m/s, 123.3 kN): a note joins them."""
    vr, fr = (5.0, 100.0), (1e4, 2e5)
    a = dict(_fold([100.0, 6.25], [1.04e5, 1.241e5], start=[16.75, 79.09e3]),
             ends=["V = 100 m/s edge", "stopped at V = 6.25 m/s, Fz = 124.1 kN: step_too_small"])
    b = dict(_fold([5.0, 6.323], [1.341e5, 1.233e5], start=[5.371, 130.9e3]),
             ends=["V = 5 m/s edge", "stopped at V = 6.323 m/s, Fz = 123.3 kN: step_too_small"])
    far = dict(_fold([50.0, 60.0], [1.5e5, 1.6e5]), ends=["stopped at V = 50 m/s", "x"])
    notes: list[str] = []
    A._broken_curves([a, b, far], vr, fr, notes)
    assert len(notes) == 1 and "one curve" in notes[0] and "0.8 kN apart" in notes[0]


def test_no_probe_where_stable_cycles_of_both_modes_are_known(compiled, monkeypatch):
    """nonlinear5 at 165.5 kN, V 20-40 m/s: the torsional Hopf branch is stable there; the
    probe at 25 m/s finds the lateral family (stable over the window); at 35 m/s both modes'
    stable cycles are then known and no probe runs (the region is `two stable cycles`
    whatever it would find)."""
    from nlgshimmy.analysis.bifurcation.cycles import CycleSettings

    m = compiled("nonlinear5")
    calls = []
    original = A._probe
    monkeypatch.setattr(A, "_probe", lambda model, q, v, *a: calls.append(v) or original(model, q, v, *a))
    _, brs, _ = A._slice(m, m.param_vector(), 165454.5, (20.0, 40.0),
                         CycleSettings(ntst=30, h0=0.05, h_max=0.4, max_steps=60), probes=2)
    assert calls == [25.0]
    assert {mode for mode, *_ in A.cycles_at(brs, 35.0)} == {"torsional", "lateral"}


@pytest.mark.slow
def test_coulomb9_lateral_fold_curve_runs_edge_to_edge(compiled):
    """coulomb9's lateral fold curve from the LPC at (16.75 m/s, 79.1 kN): at the cycles'
    corrector tolerance 1e-9 it stalled at (6.25 m/s, 124.1 kN) (max|r| 1.24e-9); at the
    atlas's FOLD_TOL it runs from the V = 100 m/s edge (104.0 kN) to the V = 5 m/s edge
    (134.3 kN), through 72.74 kN at 50 m/s (the `cycles` branch's fold, 72729.8 N). The mesh
    adapts along the curve: every point's error estimate stays within 1.5 mesh_tol (on the
    slice's fixed mesh it reached 9.7e-4 at 8.4 m/s, and the curve lay 0.17 % off a uniform
    ntst-120 curve there; adapted: 5e-5). ~20 s."""
    from nlgshimmy.analysis.bifurcation.cycles import CycleSettings

    m = compiled("coulomb9")
    fz = np.linspace(1e4, 2e5, 12)[4]
    _, brs, _ = A._slice(m, m.param_vector(), fz, (5.0, 100.0),
                         CycleSettings(ntst=30, h0=0.05, h_max=0.4, max_steps=200))
    lpc = [(br, s, fz) for br in brs for s in br.special if s.kind == "LPC" and s.located
           and abs(s.parameter - 16.75) < 0.1]
    notes: list[str] = []
    (fc,) = A._fold_curves(m, lpc[:1], (5.0, 100.0), (1e4, 2e5), notes)
    assert fc["ends"] == ["V = 100 m/s edge", "V = 5 m/s edge"] and not notes
    V, F = np.asarray(fc["V"]), np.asarray(fc["Fz"])
    assert np.interp(50.0, V[::-1], F[::-1]) == pytest.approx(72730.0, rel=1e-3)
    assert F[-1] == pytest.approx(134.3e3, rel=0.01)
    assert max(fc["mesh_error"]) <= A.FOLD_MESH_SLACK * CycleSettings().mesh_tol
    assert max(fc["ntst"]) >= 30  # it started from the slice's ntst-30 cycles


def test_a_probe_run_on_a_known_cycle_starts_no_branch_again():
    """A settled run on a cycle the branch holds with uncertain stability, or a torus run
    whose peaks spread 6 % around a branch cycle, is that cycle: matched (no new branch
    retracing the family, which cost nonlinear9's atlas most of its probe time); a cycle the
    branch holds as certainly unstable is not (k_lambda = 3's hidden large cycle)."""
    br = _branch([20.0, 30.0, 40.0], [0.1, 0.1, 0.1], [0.01, 0.01, 0.01],
                 stable=np.array([True, False, False]))
    br.uncertain = np.array([False, True, False])
    br.n_unstable = np.array([0, 0, 1])
    assert A.cycles_at([br], 25.0, 0.1, 0.01) == []  # stable required: uncertain at 30
    assert A.cycles_at([br], 25.0, 0.1, 0.01, uncertain_stable=True)
    assert A.cycles_at([br], 35.0, 0.1, 0.01, uncertain_stable=True) == []  # unstable at 40
    assert A.cycles_at([br], 25.0, 0.106, 0.0106, stable=False) == []
    assert A.cycles_at([br], 25.0, 0.106, 0.0106, stable=False, rtol=0.06)


def test_atlas_figure_draws_inconclusive_verified_points_apart():
    """Verified points whose runs had not settled (code 0.5) are not drawn as disagreeing."""
    at = A.StabilityAtlas("toy", "h", {}, np.array([5.0, 100.0]), np.array([1e4, 2e5]),
                          np.zeros((2, 2), int), [], [], [],
                          verification={"points": [[20.0, 5e4, 1.0], [30.0, 9e4, 0.5]]})
    ax = at.plot().axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "verified: inconclusive (runs not settled)" in labels
    assert "verified: runs disagree" not in labels


def test_probes_go_where_the_atlas_has_no_stable_state(compiled):
    """nonlinear5 at 150 kN, V 20-40 m/s: straight rolling is unstable throughout; with no
    branch the whole interval is unexplained (one probe in its middle); a stable branch over
    20-30 m/s leaves 30-40 m/s (probe at its middle)."""
    m = compiled("nonlinear5")
    q = m.param_vector(Fz=1.5e5)
    assert A._unexplained(m, q, (20.0, 40.0), []) == [pytest.approx(30.0)]
    br = _branch([20.0, 30.0], [0.02, 0.02], [0.01, 0.01])
    (mid,) = A._unexplained(m, q, (20.0, 40.0), [br])
    assert mid == pytest.approx(35.1, abs=0.3)


def test_a_probe_cycle_that_newton_puts_on_a_known_branch_is_not_traced_again(compiled, monkeypatch):
    """nonlinear9 at 113.6 kN: the probe at 12.92 m/s settles (delta0 = 0.2 rad) on a cycle
    that collocation finds certainly unstable and on the lateral Hopf branch, and the one at
    92.08 m/s is still modulated while its corrected cycle is that branch's stable one:
    neither starts a branch (each retraced the family before, 2.4 s of the slice's 15 s)."""
    from nlgshimmy.analysis.bifurcation import cycles as C
    from nlgshimmy.analysis.bifurcation.cycles import CycleSettings

    m = compiled("nonlinear9")
    starts = []
    original = C.continue_cycles
    monkeypatch.setattr(C, "continue_cycles", lambda *a, **k: starts.append(k.get("start", ""))
                        or original(*a, **k))
    A._slice(m, m.param_vector(), 113636.36, (5.0, 100.0),
             CycleSettings(ntst=30, h0=0.05, h_max=0.4, max_steps=200), probes=6)
    assert [s for s in starts if s.startswith("settled run")] == []
