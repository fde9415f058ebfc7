"""The generated run routine (analysis/nonlinear/run_driver.py + codegen/run_driver.c).

Independent references: CVODES at tight tolerance (sampled at 20 kHz, so its sampled
amplitudes are low by <= 1 - cos(pi 17 Hz / 20 kHz) = 4e-6), closed forms (damped linear
oscillator, Stuart-Landau cycle, a piecewise-linear input), and the routine's own
convergence under refinement.
"""

from __future__ import annotations

import ctypes
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import pytest
import sympy as sp

from nlgshimmy.analysis.compiled import CompiledModel
from nlgshimmy.analysis.nonlinear import run_driver
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, StateLimits, simulate
from nlgshimmy.codegen.build import ensure_built
from nlgshimmy.model import model_names
from nlgshimmy.model.symbolic import StateInfo, SymbolicModel

TIGHT_CVODES = dict(integrator="cvodes", method="bdf", reltol=1e-10, abstol=1e-12, max_steps=10**7,
                    sample_rate=20000.0)
TIGHT_DRIVER = dict(reltol=1e-10, abstol=1e-12, stroke_abstol=None, max_steps=10**7)


def _small_model(name, states, rhs, params=("k_psi", "c_psi", "Iz")) -> SymbolicModel:
    """A first-order model x_dot = rhs in symbols ``states`` (names), parameters of family nlg."""
    xs = tuple(sp.Symbol(s, real=True) for s in states)
    ps = tuple(sp.Symbol(s, real=True) for s in params)
    env = {**{s.name: s for s in xs}, **{s.name: s for s in ps}}
    forcing = sp.Matrix([sp.sympify(e, locals=env) for e in rhs])
    return SymbolicModel(name=name, description=name, family="nlg", states=xs,
                         state_info=tuple(StateInfo(s, "-", s) for s in states), params=ps,
                         mass=sp.eye(len(xs)), forcing=forcing)


def _switching_oscillator() -> SymbolicModel:
    from dataclasses import replace

    m = _small_model("switching", ("psi", "psi_dot"), ("psi_dot", "-k_psi*psi/Iz"))
    psi_dot, c_psi = m.states[1], m.params[1]
    return replace(m, switching={"rate": (psi_dot, c_psi)})


@pytest.fixture(scope="module")
def small_models(tmp_path_factory):
    root = tmp_path_factory.mktemp("generated")
    models = {
        # x'' + c x' + k x = 0 with Iz = 1: psi, psi_dot
        "oscillator": _small_model("oscillator", ("psi", "psi_dot"),
                                   ("psi_dot", "-(k_psi*psi + c_psi*psi_dot)/Iz")),
        # Stuart-Landau: r' = mu r - r^3, theta' = omega; mu = k_psi, omega = c_psi
        "stuart_landau": _small_model("stuart_landau", ("psi", "chi"),
                                      ("k_psi*psi - c_psi*chi - (psi**2 + chi**2)*psi",
                                       "c_psi*psi + k_psi*chi - (psi**2 + chi**2)*chi")),
        # f is NaN beyond t = 1 (clock state psi, sqrt(1 - psi))
        "nan_after_one": _small_model("nan_after_one", ("tau", "chi"), ("1", "sqrt(1 - tau)")),
        # tau' = k_psi: with a schedule of k_psi, tau is the integral of a piecewise-linear input
        "integrator": _small_model("integrator", ("tau",), ("k_psi",)),
        # the undamped oscillator with a switching output s = psi_dot of layer width c_psi
        "switching": _switching_oscillator(),
    }
    return {k: CompiledModel.from_manifest_entry(ensure_built(m, root=root)) for k, m in models.items()}


def _settings(model, t_end, t_samples, **kw) -> run_driver.DriverSettings:
    base = dict(t_end=t_end, rtol=1e-8, atol=np.full(model.n_states, 1e-12), max_steps=10**6,
                t_samples=np.asarray(t_samples, float))
    base.update(kw)
    return run_driver.DriverSettings(**base)


@pytest.mark.parametrize("name", ["linear5", "nonlinear5", "nonlinear9", "coulomb9", "somieski1997"])
def test_f_with_precomputed_parameter_terms_equals_f(compiled, rng, name):
    """The driver's f_q(x, q(p)) is the model's f(x, p) (to rounding) at random points."""
    from model_points import random_point

    m = compiled(name)
    f, f_q, q = (m.casadi_function(k) for k in ("f", "f_q", "q"))
    assert q.nnz_out(0) > 0
    for _ in range(20):
        x, p = random_point(m, rng)
        a = np.asarray(f(x, p)).ravel()
        b = np.asarray(f_q(x, q(p))).ravel()
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.max(np.abs(a)))


def _emitted_rhs(path):
    lib = ctypes.CDLL(str(path))
    fn = lib.nlg_rhs
    fn.argtypes = [ctypes.POINTER(ctypes.c_double)] * 3
    return fn, ctypes.c_int.in_dll(lib, "nlg_rhs_emitted").value


@pytest.mark.parametrize("name", model_names())
def test_emitted_rhs_equals_f_in_every_library(compiled, rng, name):
    """The run routine's emitted f_q (straight-line C, inline kernels, shared reciprocals) is
    CasADi's f (to rounding) at random points, in the baseline and in the run library of this
    machine's level, and both give the same bits (no fused multiply-adds)."""
    from model_points import random_point

    m = compiled(name)
    f, q = m.casadi_function("f"), m.casadi_function("q")
    libs = {m.library_path, m.run_library_path}
    calls = [_emitted_rhs(p) for p in libs]
    assert all(emitted == 1 for _, emitted in calls)
    ptr = ctypes.POINTER(ctypes.c_double)
    for _ in range(20):
        x, p = random_point(m, rng)
        a = np.asarray(f(x, p)).ravel()
        qv = np.asarray(q(p)).ravel().copy()
        outs = []
        for fn, _ in calls:
            out = np.zeros(m.n_states)
            fn(x.ctypes.data_as(ptr), qv.ctypes.data_as(ptr), out.ctypes.data_as(ptr))
            outs.append(out)
        np.testing.assert_allclose(outs[0], a, rtol=1e-11, atol=1e-11 * np.max(np.abs(a)))
        for o in outs[1:]:
            np.testing.assert_array_equal(o, outs[0])


# --- closed forms -----------------------------------------------------------------------
def _oscillator_exact(t, k, c, x0):
    wd = math.sqrt(k - c * c / 4)
    a = c / 2
    return x0 * np.exp(-a * t) * (np.cos(wd * t) + a / wd * np.sin(wd * t))


@pytest.mark.parametrize("mode, order", [("explicit", 5), ("implicit", 4)])
def test_convergence_order_on_a_linear_oscillator(small_models, mode, order):
    """Fixed steps h (hmax = h0 = h, loose tolerance: no rejection): the error at t = 2 s
    falls as h^order (Dormand-Prince 5, Rosenbrock ROS4 4)."""
    m = small_models["oscillator"]
    k, c = (2 * math.pi * 3) ** 2, 1.5
    p = np.array([k, c, 1.0])
    T = 2.0
    errs = []
    steps = (2e-3, 1e-3, 5e-4)
    for h in steps:
        s = _settings(m, T, [T], rtol=0.5, atol=np.full(2, 1.0), h0=h, hmax=h, stiff_mode=mode,
                      layers=False)
        r = run_driver.run(m, p, np.array([1.0, 0.0]), s)
        assert r.status == "ok" and r.counters["rejected"] == 0
        assert r.counters["steps"] == pytest.approx(T / h, abs=1)
        errs.append(abs(r.x[0, -1] - _oscillator_exact(T, k, c, 1.0)))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.35), (errs, rates)


def test_dense_output_and_refined_extrema_match_the_closed_form(small_models):
    """Samples between steps (4th-order dense output) and the extrema located on it."""
    m = small_models["oscillator"]
    k, c = (2 * math.pi * 3) ** 2, 1.5
    p = np.array([k, c, 1.0])
    ts = np.linspace(0, 2.0, 1001)
    s = _settings(m, 2.0, ts, rtol=1e-9, ext_states=(0,), ext_t0=0.5, ext_cap=100)
    r = run_driver.run(m, p, np.array([1.0, 0.0]), s)
    assert np.max(np.abs(r.x[0] - _oscillator_exact(ts, k, c, 1.0))) < 1e-8
    te, xe = r.extrema[0]
    wd = math.sqrt(k - c * c / 4)
    n0 = math.ceil(0.5 * wd / math.pi)
    expect_t = np.pi * np.arange(n0, n0 + te.size) / wd  # x' = 0 where sin(wd t) = 0
    assert te.size == int(2.0 * wd / math.pi) - n0 + 1
    assert np.max(np.abs(te - expect_t)) < 1e-7
    assert np.max(np.abs(xe - _oscillator_exact(te, k, c, 1.0))) < 1e-9


def test_stuart_landau_cycle_amplitude_and_period(small_models):
    """Cycle radius sqrt(mu) and frequency omega / 2 pi through simulate() and the metrics."""
    m = small_models["stuart_landau"]
    mu, omega = 0.64, 2 * math.pi * 5.0  # radius 0.8 (inside the |psi| <= 1 rad limit)
    opts = SimulationOptions(t_end=20.0, window=4.0, reltol=1e-8, abstol=1e-10)
    r = simulate(m, np.array([mu, omega, 1.0]), opts, x0=np.array([0.4, 0.0]))
    assert r.status == "ok"
    met = r.metrics()
    assert met.psi_amp == pytest.approx(math.sqrt(mu), rel=1e-6)
    assert met.frequency == pytest.approx(omega / (2 * math.pi), rel=1e-5)
    assert abs(met.growth_rate) < 1e-5
    te, _ = r.extrema["psi"]
    assert np.diff(te)[1:].mean() == pytest.approx(math.pi / omega, rel=1e-7)


# --- statuses -----------------------------------------------------------------------------
def test_nan_in_f_is_a_failure_at_the_right_time(small_models):
    m = small_models["nan_after_one"]
    opts = SimulationOptions(t_end=3.0, window=1.0)
    r = simulate(m, np.array([1.0, 1.0, 1.0]), opts, x0=np.array([0.0, 0.0]))
    assert r.status == "failed" and "not finite" in r.message
    assert 0.999 < r.t_stop <= 1.0 and np.all(np.isfinite(r.x))
    assert r.metrics().classification == "failed"
    r = simulate(m, np.array([1.0, 1.0, 1.0]), opts, x0=np.array([2.0, 0.0]))
    assert r.status == "failed" and "initial state" in r.message and r.t_stop == 0.0


@pytest.mark.parametrize("name, V, Fz, limits, status", [
    ("nonlinear5", 50.0, 1.5e5, StateLimits(state_abs_max={"psi": 0.05}), "state-limit"),
    ("linear5", 80.0, 1.8e5, StateLimits(divergence_factor=1.0), "diverged"),
    ("somieski1997", 40.0, 9e3, StateLimits(divergence_factor=1.0), "diverged")])
def test_state_limit_and_divergence_statuses_match_cvodes(compiled, name, V, Fz, limits, status):
    """A limit cycle beyond a tight psi bound (state-limit) and unstable linear5 / Somieski
    points growing without bound (diverged, with divergence_factor 1: beyond the bound at all)."""
    m = compiled(name)
    p = m.param_vector(V=V, Fz=Fz)
    got = {}
    for integ in ("generated", "cvodes"):
        r = simulate(m, p, SimulationOptions(limits=limits, integrator=integ))
        got[integ] = r.t_stop
        assert r.status == status, (integ, r.message)
        assert "psi" in r.message and np.all(np.isfinite(r.x))
    # the generated routine stops at the first step beyond, CVODES at the end of its 5 s segment
    assert got["generated"] <= got["cvodes"] <= got["generated"] + 5.0


# --- against CVODES on every registered NLG model -------------------------------------------
LIMIT_CYCLES = [("nonlinear5", 50.0, 1.5e5), ("nonlinear9", 50.0, 1.5e5), ("coulomb9", 50.0, 1.5e5)]


@pytest.mark.parametrize("name, V, Fz", LIMIT_CYCLES)
def test_limit_cycle_amplitudes_match_cvodes(compiled, name, V, Fz):
    m = compiled(name)
    p = m.param_vector(V=V, Fz=Fz)
    ref = simulate(m, p, SimulationOptions(**TIGHT_CVODES)).metrics()
    got = simulate(m, p, SimulationOptions(reltol=1e-9, abstol=1e-11, stroke_abstol=None)).metrics()
    assert ref.classification == got.classification != "stable"
    for key in ("psi_amp", "delta_amp", "eta_amp"):
        a, b = getattr(got, key), getattr(ref, key)
        if not math.isnan(b):
            assert a == pytest.approx(b, rel=1e-4), key
    if name == "coulomb9":  # the bench point: default tolerances meet the 1e-4 accuracy goal
        dflt = simulate(m, p).metrics()
        assert dflt.psi_amp == pytest.approx(ref.psi_amp, rel=1e-4)
        assert dflt.delta_amp == pytest.approx(ref.delta_amp, rel=1e-4)


@pytest.mark.parametrize("name, V, Fz", [("linear5", 40.0, 5e4), ("nonlinear5", 40.0, 5e4),
                                         ("nonlinear9", 78.1, 4.45e4), ("coulomb9", 78.1, 4.45e4)])
def test_decay_rates_at_stable_points_match_cvodes(compiled, name, V, Fz):
    m = compiled(name)
    p = m.param_vector(V=V, Fz=Fz)
    kw = dict(t_end=6.0, window=4.0, psi0=1e-2)
    ref = simulate(m, p, SimulationOptions(**TIGHT_CVODES, **kw)).metrics()
    got = simulate(m, p, SimulationOptions(**kw)).metrics()
    assert ref.growth_rate < -0.01 and got.classification == ref.classification
    assert got.growth_rate == pytest.approx(ref.growth_rate, rel=1e-3)


@pytest.mark.parametrize("stiffness", ["auto", "implicit"])
def test_rosenbrock_pair_matches_cvodes_on_coulomb9(compiled, stiffness):
    """The implicit ROS4 pair (alone, or switched in on the stiffness test: the stroke's
    orifice damping on the touchdown, the stuck friction at stable points): the decay rate at
    a stable point within 1e-3, the bench cycle's amplitudes within 1e-4."""
    m = compiled("coulomb9")
    p = m.param_vector(V=78.1, Fz=4.45e4)
    kw = dict(t_end=6.0, window=4.0, psi0=1e-2)
    ref = simulate(m, p, SimulationOptions(**TIGHT_CVODES, **kw)).metrics()
    r = simulate(m, p, SimulationOptions(stiffness=stiffness, **kw))
    assert r.counters["stiff_steps"] >= 40 and r.counters["jac_evals"] >= r.counters["stiff_steps"]
    assert r.metrics().growth_rate == pytest.approx(ref.growth_rate, rel=1e-3)
    if stiffness == "auto":
        p = m.param_vector(V=50.0, Fz=1.5e5)
        ref = simulate(m, p, SimulationOptions(**TIGHT_CVODES)).metrics()
        r = simulate(m, p, SimulationOptions(stiffness="auto"))
        assert r.counters["stiff_switches"] >= 1 and r.counters["stiff_steps"] >= 40
        got = r.metrics()
        assert got.psi_amp == pytest.approx(ref.psi_amp, rel=1e-4)
        assert got.delta_amp == pytest.approx(ref.delta_amp, rel=1e-4)


# --- switching layers ---------------------------------------------------------------------
def test_layer_handling_at_the_sharp_reversal_point(compiled):
    """V = 72.9 m/s, Fz = 200 kN on the contact-load formulation from its static equilibrium
    (where this point was found): eta_dot ~ 1e-4 m/s at the reversal, the Coulomb torque flips
    within ~20 us. At rtol 1e-5 stepping through the layer reaches the reference amplitudes
    within 1e-4; plain step control does not."""
    m = compiled("coulomb9_contact")
    p = m.param_vector(V=72.9, Fz=2e5)
    ref = simulate(m, p, SimulationOptions(start="static", **TIGHT_DRIVER)).metrics()

    def error(layers):
        r = simulate(m, p, SimulationOptions(start="static", reltol=1e-5, abstol=1e-7, layers=layers))
        assert r.counters["layer_crossings"] > (900 if layers else -1)
        met = r.metrics()
        return max(abs(met.psi_amp / ref.psi_amp - 1), abs(met.delta_amp / ref.delta_amp - 1))

    assert error(True) < 1e-4 < error(False)


@pytest.mark.parametrize("width, crossings", [(0.1, 19), (10.0, 0)])
def test_layer_crossings_count_passages_not_sign_changes(small_models, width, crossings):
    """psi = cos(2 pi t): s = psi_dot changes sign 20 times in 10 s. With a layer of width 0.1
    (edge 0.2 << 2 pi) each sign change after the first exit is a passage; with width 10
    (edge 20 > 2 pi) s never leaves the layer: no crossing."""
    m = small_models["switching"]
    p = np.array([(2 * math.pi) ** 2, width, 1.0])
    s = _settings(m, 10.0, [10.0], rtol=1e-8, atol=np.full(2, 1e-10))
    r = run_driver.run(m, p, np.array([1.0, 0.0]), s)
    assert r.status == "ok" and r.counters["layer_crossings"] == crossings


def test_a_model_without_switching_outputs(compiled):
    m = compiled("nonlinear9")
    assert m.entry.switching_names == []
    p = m.param_vector(V=50.0, Fz=1.5e5)
    on = simulate(m, p, SimulationOptions(t_end=3.0, window=1.0))
    off = simulate(m, p, SimulationOptions(t_end=3.0, window=1.0, layers=False))
    assert on.counters["layer_crossings"] == on.counters["sw_evals"] == 0
    np.testing.assert_array_equal(on.x, off.x)
    assert compiled("coulomb9").entry.switching_names == ["friction_slip", "friction_axial_slip"]
    assert compiled("coulomb9_contact").entry.switching_names == ["friction_slip"]


# --- inputs, threads -----------------------------------------------------------------------
@dataclass
class _Inputs:
    t: np.ndarray
    names: list
    values: np.ndarray


@pytest.mark.parametrize("stiffness", ["explicit", "implicit"])
def test_piecewise_linear_input_schedule(small_models, stiffness):
    """psi' = k_psi(t), k_psi: 0 -> 2 over [0, 1] s, 2 until 2 s, held after the last knot
    (the implicit pair needs its df/dt term here: f depends on t alone)."""
    m = small_models["integrator"]
    inputs = _Inputs(np.array([0.0, 1.0, 2.0]), ["k_psi"], np.array([[0.0], [2.0], [2.0]]))
    opts = SimulationOptions(t_end=3.0, window=1.0, reltol=1e-10, abstol=1e-12, stiffness=stiffness)
    r = simulate(m, np.array([5.0, 0.0, 1.0]), opts, x0=np.array([0.0]), inputs=inputs)
    exact = np.where(r.t <= 1.0, r.t**2, 1.0 + 2.0 * (r.t - 1.0))  # held at 2 after t = 2 s
    assert r.status == "ok" and np.max(np.abs(r.x[0] - exact)) < 1e-9
    with pytest.raises(ValueError, match="strictly increasing"):
        simulate(m, np.array([5.0, 0.0, 1.0]), opts, x0=np.array([0.0]),
                 inputs=_Inputs(np.array([1.0, 0.0]), ["k_psi"], np.zeros((2, 1))))
    with pytest.raises(ValueError, match="not parameters"):
        simulate(m, np.array([5.0, 0.0, 1.0]), opts, x0=np.array([0.0]),
                 inputs=_Inputs(np.array([0.0]), ["Fz"], np.zeros((1, 1))))


def test_two_threads_give_the_serial_results(compiled):
    m = compiled("coulomb9")
    points = [m.param_vector(V=50.0, Fz=1.5e5), m.param_vector(V=72.9, Fz=2e5)]
    opts = SimulationOptions(t_end=4.0, window=1.0)
    from nlgshimmy.analysis.nonlinear.simulate import initial_state

    x0s = [initial_state(m, p) for p in points]  # CompiledModel buffers: one thread only
    serial = [simulate(m, p, opts, x0=x) for p, x in zip(points, x0s, strict=True)]
    with ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(lambda px: simulate(m, px[0], opts, x0=px[1]),
                                 list(zip(points, x0s, strict=True)) * 2))
    for r, s in zip(threaded, serial * 2, strict=True):
        np.testing.assert_array_equal(r.x, s.x)
        assert r.counters == s.counters
