"""Response metrics on synthetic signals with known amplitude, frequency and growth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nlgshimmy.analysis.nonlinear.history import SimulationResult
from nlgshimmy.analysis.nonlinear.metrics import (
    CLASSES,
    NO_SHIMMY,
    ONSET,
    SHIMMY,
    MetricOptions,
    classify,
    crossing_frequency,
    growth_rate,
    half_peak_to_peak,
    response_metrics,
)
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate

T = np.arange(0.0, 5.0, 1e-3)


def _result(psi, delta, status="ok", lg0=2.5, eta=None, options=None):
    names = ["psi", "psi_dot", "delta", "delta_dot", "lambda"]
    x = np.vstack([psi, np.gradient(psi, T), delta, np.gradient(delta, T), 0 * T])
    if eta is not None:
        names += ["eta"]
        x = np.vstack([x, eta])
    return SimulationResult("synthetic", names, [], T, x, np.zeros((0, T.size)), status, T[-1], 0.0,
                            p=np.array([lg0]), param_names=["lg0"], options=options)


def test_amplitude_is_half_peak_to_peak_independent_of_offset():
    s = 0.3 + 0.07 * np.sin(2 * np.pi * 9.3 * T + 0.4)
    assert half_peak_to_peak(s) == pytest.approx(0.07, rel=1e-4)


def test_amplitude_over_several_parts_is_that_of_their_concatenation():
    rng = np.random.default_rng(3)
    a, b, empty = rng.normal(size=500), rng.normal(scale=3.0, size=7), np.zeros(0)
    assert half_peak_to_peak(a, b) == half_peak_to_peak(np.concatenate([a, b]))
    assert half_peak_to_peak(a, empty) == half_peak_to_peak(a)
    assert half_peak_to_peak(empty, b) == half_peak_to_peak(b)
    assert math.isnan(half_peak_to_peak(a, np.array([1.0, math.nan])))  # as np.max: NaN wins
    with pytest.raises(ValueError, match="empty"):
        half_peak_to_peak(empty, empty)


def test_crossing_frequency_of_a_sine():
    f0 = 13.77
    assert crossing_frequency(T, np.sin(2 * np.pi * f0 * T + 1.0) + 0.5) == pytest.approx(f0, rel=1e-4)
    assert math.isnan(crossing_frequency(T, T))  # no oscillation: undefined, not zero


@pytest.mark.parametrize("sigma", [-0.8, 0.0, 0.35])
def test_growth_rate_of_an_exponential_envelope(sigma):
    s = np.exp(sigma * T) * np.sin(2 * np.pi * 11.0 * T)
    assert growth_rate(T, s) == pytest.approx(sigma, abs=2e-3)


def test_classification_thresholds_are_options():
    o = MetricOptions(stable_amplitude=1e-3, dominance_ratio=1.0)
    assert classify(5e-4, 9e-4, "ok", o) == "stable"
    assert classify(0.05, 0.01, "ok", o) == "rotational-dominant"
    assert classify(0.01, 0.05, "ok", o) == "lateral-dominant"
    assert classify(0.01, 0.05, "ok", MetricOptions(dominance_ratio=0.1)) == "rotational-dominant"
    assert classify(5e-4, 9e-4, "ok", MetricOptions(stable_amplitude=1e-4, shimmy_amplitude=1e-4)
                    ) == "lateral-dominant"
    assert classify(0, 0, "diverged") == classify(0, 0, "state-limit") == "diverged"
    assert classify(0, 0, "failed") == "failed"
    # small but still growing at the end of the run: not stable
    assert classify(5e-4, 9e-4, "ok", o, growth=0.05) == "growing"
    assert classify(5e-4, 9e-4, "ok", o, growth=0.005) == "stable"
    assert classify(5e-4, 9e-4, "ok", o, growth=-0.2) == "stable"


def test_a_model_without_a_delta_state_is_classified_by_psi_alone(compiled):
    """somieski1997 has no delta: its NaN delta amplitude neither keeps a decayed response out
    of 'stable' nor makes a torsional shimmy 'lateral-dominant' (both happened before)."""
    nan = math.nan
    assert classify(2e-16, nan) == "stable"
    assert classify(0.05, nan) == "rotational-dominant"
    assert classify(5e-4, nan, growth=0.05) == "growing"
    m = compiled("somieski1997")
    r = simulate(m, m.param_vector(V=10.0, Fz=9e3), SimulationOptions(t_end=6.0, window=2.0))
    met = r.metrics()
    assert math.isnan(met.delta_amp) and met.psi_amp < 1e-6 and met.classification == "stable"


def test_a_large_but_clearly_decaying_response_is_decaying_not_shimmy():
    o = MetricOptions(stable_amplitude=1e-3, growth_tol=0.01)
    assert classify(0.006, 2e-5, "ok", o, growth=-0.84) == "decaying"  # was rotational-dominant
    assert classify(0.001, 0.05, "ok", o, growth=-0.02) == "decaying"
    # a limit cycle (|growth| < growth_tol) or unknown growth: still shimmy
    assert classify(0.006, 2e-5, "ok", o, growth=-0.005) == "rotational-dominant"
    assert classify(0.006, 2e-5, "ok", o) == "rotational-dominant"  # NaN growth
    assert classify(2e-5, 0.006, "ok", o, growth=-0.005) == "lateral-dominant"
    assert classify(5e-4, 9e-4, "ok", o, growth=-0.84) == "stable"  # small: stable, as before
    assert classify(0.006, 2e-5, "ok", MetricOptions(growth_tol=1.0), growth=-0.84) == "rotational-dominant"
    assert classify(0, 0, "diverged", o, growth=-1.0) == "diverged"
    # it first grew beyond psi(0): a shimmy settling onto / between limit cycles, not decaying
    assert classify(0.006, 2e-5, "ok", o, growth=-0.84, grew=True) == "rotational-dominant"
    assert classify(2e-5, 0.006, "ok", o, growth=-0.84, grew=True) == "lateral-dominant"
    # appended at the end: the integer codes stored in existing maps keep their meaning
    assert CLASSES[:7] == ("stable", "rotational-dominant", "lateral-dominant", "diverged", "failed",
                           "growing", "decaying") and CLASSES.index("onset") == len(CLASSES) - 1
    assert set(NO_SHIMMY) == {"stable", "decaying"}


def test_a_response_still_growing_at_the_end_is_growing_at_any_amplitude():
    """Growth faster than growth_tol at t_end: the response has not reached its attractor, so
    it is neither stable nor a shimmy class, however large it already is."""
    o = MetricOptions(stable_amplitude=1e-3, growth_tol=0.01, shimmy_amplitude=5e-3)
    assert classify(1.3e-3, 6.5e-4, "ok", o, growth=0.034) == "growing"  # onset, was rotational
    assert classify(0.011, 0.029, "ok", o, growth=0.0114) == "growing"  # a cycle still building up
    assert classify(0.15, 0.001, "ok", o, growth=0.05) == "growing"
    assert classify(0.15, 0.001, "ok", o, growth=0.009) == "rotational-dominant"  # settled
    assert classify(0.011, 0.029, "ok", o, growth=-0.009) == "lateral-dominant"


def test_a_small_response_that_neither_grows_nor_decays_is_onset_not_shimmy():
    """Above the stable amplitude but below shimmy_amplitude, with |growth| <= growth_tol (or
    unknown): it has neither died out nor developed into shimmy."""
    o = MetricOptions(stable_amplitude=1e-3, growth_tol=0.01, shimmy_amplitude=5e-3)
    assert classify(2e-3, 1e-3, "ok", o, growth=0.0) == "onset"
    assert classify(1e-3, 4.9e-3, "ok", o) == "onset"  # NaN growth
    assert classify(2e-3, 1e-3, "ok", o, growth=-0.5, grew=True) == "onset"  # small, settling
    assert classify(2e-3, 1e-3, "ok", o, growth=-0.5) == "decaying"  # the start dying out
    assert classify(5.1e-3, 1e-3, "ok", o, growth=0.0) == "rotational-dominant"
    assert classify(2e-3, 1e-3, "ok", MetricOptions(shimmy_amplitude=1e-3)) == "rotational-dominant"
    assert set(SHIMMY) == {"rotational-dominant", "lateral-dominant"}
    assert set(ONSET) == {"growing", "onset"} and not set(ONSET) & set(NO_SHIMMY + SHIMMY)
    with pytest.raises(ValueError, match="shimmy_amplitude"):
        MetricOptions(stable_amplitude=1e-3, shimmy_amplitude=5e-4)


def test_rotational_and_lateral_dominance_compare_the_two_angles_in_rad():
    """psi and delta are both rotations of the gear's bottom P_B relative to P_T [rad] (the
    paper's Fig. 11 amplitudes): the class compares them directly at dominance_ratio 1."""
    o = MetricOptions()
    assert classify(0.0300, 0.0299, "ok", o) == "rotational-dominant"
    assert classify(0.0299, 0.0300, "ok", o) == "lateral-dominant"
    assert classify(0.03, 0.02, "ok", MetricOptions(dominance_ratio=2.45)) == "lateral-dominant"


def test_synthetic_decaying_response_metrics():
    from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions

    opts = SimulationOptions(t_end=5.0, window=1.0, psi0=0.02)
    psi = 0.02 * np.exp(-0.8 * T) * np.cos(2 * np.pi * 10 * T)  # the initial disturbance dying out
    m = response_metrics(_result(psi, 1e-3 * psi, options=opts))
    assert m.psi_amp > 1e-3 and m.growth_rate == pytest.approx(-0.8, abs=5e-3)
    assert m.classification == "decaying"
    # the run had grown from psi(0) = 0.02 to 0.1 rad and now decays: still shimmy (settling)
    psi = 0.1 * np.exp(-0.8 * T) * np.cos(2 * np.pi * 10 * T)
    m = response_metrics(_result(psi, 1e-3 * psi, options=opts))
    assert m.growth_rate < -0.5 and m.classification == "rotational-dominant"


def test_response_metrics_strokes_and_dominant_frequency():
    psi = 0.1 * np.sin(2 * np.pi * 10 * T)
    delta = 0.004 * np.sin(2 * np.pi * 10 * T + 0.3)
    m = response_metrics(_result(psi, delta, lg0=2.2, eta=0.55 + 1e-4 * np.sin(2 * np.pi * 20 * T)))
    assert m.classification == "rotational-dominant"
    assert m.psi_amp == pytest.approx(0.1, rel=1e-3)
    assert m.delta_star_amp == pytest.approx(2.2 * 0.004, rel=1e-3)
    assert m.eta_amp == pytest.approx(1e-4, rel=3e-3)  # sampling: 1 - cos(pi 20 Hz / 1 kHz)
    assert m.eta_mean == pytest.approx(0.55, rel=1e-6)
    assert m.frequency == pytest.approx(10.0, rel=1e-3)
    assert math.isnan(m.beta_amp)  # the model has no beta


def test_a_run_that_did_not_finish_has_no_amplitude():
    m = response_metrics(_result(0 * T, 0 * T, status="diverged"))
    assert m.classification == "diverged" and math.isnan(m.psi_amp) and math.isnan(m.delta_amp)


@pytest.mark.parametrize("kw, name", [({"stable_amplitude": 0.0}, "stable_amplitude"),
                                      ({"dominance_ratio": -1.0}, "dominance_ratio")])
def test_bad_metric_options(kw, name):
    with pytest.raises(ValueError, match=name):
        MetricOptions(**kw)


def test_slowly_growing_point_is_not_called_stable(compiled):
    """Just past nonlinear5's linear boundary the response is still small after 30 s but
    grows at the eigenvalue's rate: it is 'growing', not 'stable' (QA finding)."""
    import numpy as np

    from nlgshimmy.analysis.linear.eigen import sorted_eig
    from nlgshimmy.analysis.nonlinear.metrics import response_metrics
    from nlgshimmy.analysis.nonlinear.simulate import simulate

    m = compiled("nonlinear5")
    p = m.param_vector(V=78.08, Fz=79.09e3)
    lam = sorted_eig(m.jac_x(np.zeros(5), p))[0][0]
    assert 0.01 < lam.real < 0.2  # linearly unstable, slowly
    met = response_metrics(simulate(m, p))
    assert met.psi_amp < 1e-3 and met.delta_amp < 1e-3
    assert met.classification == "growing"
    assert abs(met.growth_rate - lam.real) < 0.2 * lam.real


@pytest.mark.parametrize("model", ["linear5", "nonlinear5"])
def test_a_short_run_at_a_stable_point_is_decaying(compiled, model):
    """V = 10 m/s, Fz = 40 kN is linearly stable, but 2 s (window t_end/3) is too short for
    psi(0) = 0.02 rad to decay below the stable amplitude: 'decaying', not rotational-dominant."""
    from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate

    m = compiled(model)
    res = simulate(m, m.param_vector(V=10.0, Fz=40e3), SimulationOptions(t_end=2.0, window=2.0 / 3))
    met = response_metrics(res)
    assert res.status == "ok" and met.psi_amp > 1e-3
    assert met.growth_rate < -0.1
    assert met.classification == "decaying"


def test_the_growing_onset_at_5_ms_148_kn_on_coulomb9_is_not_rotational_dominant(compiled):
    """coulomb9 at V = 5 m/s, Fz = 148 kN (the quick grid's onset row) without vertical tyre
    damping: a 1.3 mrad response still growing at 0.034 1/s at t = 30 s. It used to be labelled
    rotational-dominant, as a settled 0.2 rad cycle; it is 'growing'. With the default tyre
    damping (ratio 0.05) the point is stable (psi 6e-7 rad at 30 s)."""
    m = compiled("coulomb9")
    fz = float(np.linspace(1e4, 2e5, 12)[8])  # 148.2 kN
    met = response_metrics(simulate(m, m.param_vector(V=5.0, Fz=fz, tyre_damping_ratio=0.0)))
    assert 1e-3 < met.psi_amp < 2e-3 and met.growth_rate > 0.01
    assert met.classification == "growing"
    damped = response_metrics(simulate(m, m.param_vector(V=5.0, Fz=fz)))
    assert damped.classification == "stable"


def test_least_squares_slope_equals_polyfit():
    """The metrics' slope (growth rate, stroke rate) is np.polyfit's to rounding."""
    from nlgshimmy.analysis.nonlinear.metrics import least_squares_slope

    rng = np.random.default_rng(3)
    for _ in range(4):
        t = np.sort(rng.uniform(25.0, 30.0, 500))
        y = -0.7 * t + 2.0 + 1e-3 * rng.standard_normal(t.size)
        assert abs(least_squares_slope(t, y) - np.polyfit(t, y, 1)[0]) <= 1e-12
