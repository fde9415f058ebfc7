"""The Thota-lineage tyre value k_lambda = 3 as a built-in set, and the paper's trends that
docs/trends.md tabulates (linear boundaries: fast)."""

from __future__ import annotations

import pytest

from nlgshimmy.analysis.linear.boundary import stability_boundary
from nlgshimmy.model.parameters import load_parameter_set

SET = "seed-table1-klambda3"


def test_klambda3_set_is_table1_with_k_lambda_3():
    s, t1 = load_parameter_set(SET), load_parameter_set("seed-table1")
    assert s["k_lambda"] == 3.0 and t1["k_lambda"] == 0.002
    assert [k for k in s.values if s[k] != t1[k]] == ["k_lambda"]


def _fz_crit(model, pset, V, **changes):
    p = model.param_vector(load_parameter_set(pset), **changes)
    return stability_boundary(model, V, p=p).critical()


def test_rake_trend_table1_vs_klambda3(compiled):
    """Table 1: more rake raises linear5's Fz_crit (the paper's trend) and lowers nonlinear5's
    (its lateral mode governs, driven by k_alpha sin(phi)); with k_lambda = 3 the two models
    agree within 5 % (both torsional) and rake changes Fz_crit by less than 10 %."""
    V = [40.0]
    phi = load_parameter_set("seed-table1")["phi"]
    for name, sign in (("linear5", 1), ("nonlinear5", -1)):
        m = compiled(name)
        lo, hi = (_fz_crit(m, "seed-table1", V, phi=f * phi)[0] for f in (0.75, 1.25))
        assert sign * (hi - lo) > 0.1 * lo  # measured: linear5 67.8 -> 79.6, nonlinear5 68.5 -> 40.9 kN
    lin, non = (_fz_crit(compiled(n), SET, V)[0] for n in ("linear5", "nonlinear5"))
    assert non == pytest.approx(lin, rel=0.05)  # measured 9.60 vs 9.85 kN
    lo, hi = (_fz_crit(compiled("linear5"), SET, V, phi=f * phi)[0] for f in (0.75, 1.25))
    assert abs(hi - lo) < 0.1 * lin  # measured 10.15 -> 9.64 kN: slightly reversed


def test_torsional_damping_acts_at_high_speed_unless_the_lateral_mode_governs(compiled):
    """Fig. 10's trend (c_psi acts at high V): halving c_psi lowers linear5's Fz_crit at 40 and
    80 m/s by > 1.3x for both tyre values, and nonlinear5's with k_lambda = 3; with Table 1,
    nonlinear5's boundary at 80 m/s is its lateral mode, which c_psi barely moves."""
    V = [40.0, 80.0]
    cases = [("linear5", "seed-table1"), ("linear5", SET), ("nonlinear5", SET)]
    for name, pset in cases:
        m = compiled(name)
        base, low = _fz_crit(m, pset, V), _fz_crit(m, pset, V, c_psi=150.0)
        assert all(b_ > 1.3 * lo for b_, lo in zip(base, low, strict=True)), (name, pset, base, low)
    m = compiled("nonlinear5")
    base, low = _fz_crit(m, "seed-table1", [80.0])[0], _fz_crit(m, "seed-table1", [80.0], c_psi=150.0)[0]
    assert base < 1.1 * low  # measured 68.8 vs 66.1 kN
