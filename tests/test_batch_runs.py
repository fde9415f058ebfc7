"""Runs in SIMD lanes (codegen/run_driver.c ``nlg_run_batch``, run_driver.run_many,
simulate.simulate_many): the lane right-hand side gives the scalar one's bits at every
vector width, and so every batched run equals its scalar run exactly (states, extrema,
counters, status), whatever runs share its lanes."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from nlgshimmy.analysis.nonlinear import run_driver
from nlgshimmy.analysis.nonlinear.maps import MAX_CHUNK, auto_chunk_size
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, StateLimits, simulate, simulate_many
from nlgshimmy.codegen import build, targets
from nlgshimmy.model import model_names

_D = ctypes.POINTER(ctypes.c_double)
#: an entry of nlg_out_one (each output alone): int (*)(const double *x, const double *p, double *y)
_OUT_ONE = ctypes.CFUNCTYPE(ctypes.c_int, _D, _D, _D)


def _levels_here() -> list[str]:
    """Target levels this CPU runs (x86-64: the baseline, AVX2 and AVX-512 builds)."""
    if not targets.is_x86_64():
        return [targets.BASELINE]
    rank = targets._probe_rank(build.find_compiler(), str(targets.CPU_LEVEL_C))
    return [lv for lv in targets.LEVELS if targets.rank(lv) <= rank]


@pytest.fixture(scope="module")
def lane_libraries(tmp_path_factory, compiled):
    """(model, level) -> ctypes library of the model's emitted right-hand side compiled for that
    level with the run part's flags (the run libraries hold one level only)."""
    tmp = tmp_path_factory.mktemp("lanes")
    cache: dict = {}

    def get(name: str, level: str):
        if (name, level) not in cache:
            m = compiled(name)
            src = next(m.library_path.parent.glob(f"{m.library_path.stem}_rhs.c"))
            so = tmp / f"{name}_{level}.so"
            flags = [*build.CFLAGS, *build.RUN_CFLAGS, *build.RHS_CFLAGS, *targets.flags(level)]
            subprocess.run([build.find_compiler(), *flags, "-shared", "-o", str(so), str(src), "-lm"],
                           check=True)
            cache[name, level] = ctypes.CDLL(str(so))
        return cache[name, level]

    return get


def _lane_flags(lib, nl: int) -> np.ndarray:
    """The lane function's flag array: nl integers of its nlg_int (64-bit with AVX-512, so that
    gcc vectorizes the 8-lane loop in 64-byte vectors; else 32-bit)."""
    size = ctypes.c_int.in_dll(lib, "nlg_rhs_lanes_int_bytes").value
    assert size in (4, 8)
    return np.zeros(nl, dtype=np.int64 if size == 8 else np.int32)


def _call_lanes(lib, fname: str, X: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(f, flags) of the lane function ``fname`` at the points X [n, nl] with parameter terms Q."""
    out, bad = np.zeros_like(X), _lane_flags(lib, X.shape[1])
    getattr(lib, fname)(X.ctypes.data_as(_D), Q.ctypes.data_as(_D), out.ctypes.data_as(_D),
                        bad.ctypes.data_as(ctypes.c_void_p))
    return out, bad


@pytest.mark.parametrize("name", model_names())
def test_lane_rhs_gives_the_scalar_bits_at_every_level(compiled, lane_libraries, rng, name):
    """nlg_rhs_lanes and nlg_rhs_lanes_small (the small-angle kernels) over NLG_LANES points equal
    nlg_rhs point by point, bit for bit, for every vector width this CPU has; no lane of
    realistic points needs the libm fallback or leaves the small angles."""
    from model_points import random_point

    m = compiled(name)
    q = m.casadi_function("q")
    widths = set()
    for level in _levels_here():
        lib = lane_libraries(name, level)
        nl = ctypes.c_int.in_dll(lib, "nlg_rhs_lanes_n").value
        widths.add(nl)
        assert ctypes.c_int.in_dll(lib, "nlg_rhs_emitted").value == 1
        for _ in range(6):
            pts = [random_point(m, rng) for _ in range(nl)]
            X = np.ascontiguousarray(np.array([x for x, _ in pts]).T)          # [n, nl]
            Q = np.ascontiguousarray(np.array([np.asarray(q(p)).ravel() for _, p in pts]).T)
            for fname in ("nlg_rhs_lanes", "nlg_rhs_lanes_small"):
                out, bad = _call_lanes(lib, fname, X, Q)
                assert not bad.any()
                for j in range(nl):
                    ref = np.zeros(m.n_states)
                    xj, qj = X[:, j].copy(), Q[:, j].copy()
                    lib.nlg_rhs(xj.ctypes.data_as(_D), qj.ctypes.data_as(_D), ref.ctypes.data_as(_D))
                    np.testing.assert_array_equal(out[:, j], ref)
    if targets.rank(_levels_here()[-1]) >= 3:
        assert max(widths) >= 4   # the lane width follows the CPU's vector unit


@pytest.mark.parametrize("name", model_names())
def test_emitted_switching_and_outputs_equal_casadis(compiled, lane_libraries, rng, name):
    """The run driver's emitted nlg_sw (every step) and nlg_out (every sample), with the inline
    kernels, equal CasADi's sw and out (libm) to 1e-14 of each output's scale at random states
    of every model; each output alone (nlg_out_one[j], for runs that keep a few) equals
    nlg_out's element j bit for bit."""
    from model_points import random_point

    m = compiled(name)
    lib = lane_libraries(name, _levels_here()[-1])
    for fname in ("nlg_sw", "nlg_out"):
        assert ctypes.c_int.in_dll(lib, f"{fname}_emitted").value == 1
    sw, out = m.casadi_function("sw"), m.casadi_function("out")
    for _ in range(6):
        x, p = random_point(m, rng)
        v = rng.standard_normal(m.n_states)
        x, p = np.ascontiguousarray(x, float), np.ascontiguousarray(p, float)
        y_ref = np.asarray(out(x, p)).ravel()
        y = np.zeros(max(y_ref.size, 1))
        assert lib.nlg_out(x.ctypes.data_as(_D), p.ctypes.data_as(_D), y.ctypes.data_as(_D)) == 0
        np.testing.assert_allclose(y[:y_ref.size], y_ref, rtol=1e-14, atol=1e-14 * np.abs(y_ref).max())
        assert ctypes.c_int.in_dll(lib, "nlg_out_one_n").value == y_ref.size
        one = (_OUT_ONE * y_ref.size).in_dll(lib, "nlg_out_one")
        for j in range(y_ref.size):
            yj = np.full(1, np.nan)
            assert one[j](x.ctypes.data_as(_D), p.ctypes.data_as(_D), yj.ctypes.data_as(_D)) == 0
            assert yj[0] == y[j] or (np.isnan(yj[0]) and np.isnan(y[j]))
        s_ref = np.asarray(sw(x, p, v)).ravel()
        if s_ref.size:
            s = np.zeros(s_ref.size)
            assert lib.nlg_sw(x.ctypes.data_as(_D), p.ctypes.data_as(_D), v.ctypes.data_as(_D),
                              s.ctypes.data_as(_D)) == 0
            np.testing.assert_allclose(s, s_ref, rtol=1e-14, atol=1e-14 * np.abs(s_ref).max())


@pytest.mark.parametrize("name", ["nonlinear5", "coulomb9"])
def test_lanes_flag_the_points_a_scalar_kernel_sends_to_libm(compiled, lane_libraries, name):
    """A lane whose trig argument leaves the kernel's range is flagged (the driver then uses the
    scalar f for it); its neighbours are not, and keep the scalar bits. A torsion beyond pi/4
    is flagged by the small-angle lane function only (the driver then calls the full one)."""
    m = compiled(name)
    level = _levels_here()[-1]
    lib = lane_libraries(name, level)
    nl = ctypes.c_int.in_dll(lib, "nlg_rhs_lanes_n").value
    assert ctypes.c_int.in_dll(lib, "nlg_rhs_lanes_small_sites").value >= 2  # sin psi, cos psi
    p = m.param_vector()
    x0 = m.equilibrium_guess(p) + 1e-3
    X = np.ascontiguousarray(np.tile(x0[:, None], (1, nl)))
    X[m.state_names.index("psi"), 0] = 1e3   # |psi| > 64 rad: libm's sin and cos
    X[m.state_names.index("psi"), 1] = 0.8   # beyond pi/4: the full kernels
    Q = np.ascontiguousarray(np.tile(np.asarray(m.casadi_function("q")(p)).ravel()[:, None], (1, nl)))
    _, bad_small = _call_lanes(lib, "nlg_rhs_lanes_small", X, Q)
    assert bad_small[0] & 2 and bad_small[1] == 2 and not bad_small[2:].any()
    out, bad = _call_lanes(lib, "nlg_rhs_lanes", X, Q)
    assert bad[0] == 1 and not bad[1:].any()
    for j in range(1, nl):
        ref = np.zeros(m.n_states)
        xj, qj = X[:, j].copy(), Q[:, j].copy()
        lib.nlg_rhs(xj.ctypes.data_as(_D), qj.ctypes.data_as(_D), ref.ctypes.data_as(_D))
        np.testing.assert_array_equal(out[:, j], ref)


def _same(a, b):
    assert a.status == b.status and a.message == b.message
    assert a.counters == b.counters
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.y, b.y)
    assert a.extrema.keys() == b.extrema.keys()
    for k in a.extrema:
        for u, v in zip(a.extrema[k], b.extrema[k], strict=True):
            np.testing.assert_array_equal(u, v)


def _grid(m, velocities, forces):
    P = []
    for v in velocities:
        for f in forces:
            P.append(m.param_vector(V=float(v), Fz=float(f)))
    return np.array(P)


def test_batched_coulomb9_map_equals_scalar_runs(compiled):
    """A 6 x 6 coulomb9 map of the paper's protocol (30 s runs, touchdown, friction layers,
    stiffness switching) in lanes: every run equals its scalar run exactly, and the metrics
    (class, amplitudes) with it."""
    m = compiled("coulomb9")
    assert run_driver.batch_lanes(m) >= 1
    P = _grid(m, np.linspace(5, 100, 6), np.linspace(1e4, 2e5, 6))
    opts = SimulationOptions()
    batched = simulate_many(m, P, opts)
    classes = set()
    for p, b in zip(P, batched, strict=True):
        a = simulate(m, p, opts)
        _same(a, b)
        np.testing.assert_array_equal(a.metrics().values(), b.metrics().values())
        classes.add(b.metrics().classification)
    assert len(classes) >= 2   # the grid holds stable points and shimmy


def test_batched_stiff_and_sharp_reversal_points(compiled):
    """V = 72.9 m/s, Fz = 200 kN (stiff touchdown, sharp friction reversals) among other points
    and among copies of itself: each run equals the scalar one."""
    m = compiled("coulomb9")
    P = _grid(m, [72.9, 72.9, 50.0, 72.9, 20.0, 72.9, 90.0, 72.9, 72.9], [2e5])
    opts = SimulationOptions()
    ref = simulate(m, P[0], opts)
    assert ref.counters["stiff_steps"] > 0 and ref.counters["layer_crossings"] > 0
    for p, b in zip(P, simulate_many(m, P, opts), strict=True):
        _same(simulate(m, p, opts) if p[m.param_names.index("V")] != 72.9 else ref, b)


def test_runs_with_their_own_settings_and_endings_share_lanes(compiled):
    """Runs of different lengths, starts, stiffness modes and a run stopped at a state limit
    share the lanes (a finished lane is refilled from the queue); each equals its scalar run."""
    m = compiled("nonlinear9")
    P = _grid(m, [20.0, 60.0, 90.0], [5e4, 1.5e5])
    P = np.concatenate([P, P, P])
    opts = []
    for i in range(len(P)):
        kw = dict(t_end=2.0 + 0.7 * i, window=1.0, psi0=0.02 + 0.01 * (i % 4),
                  stiffness=("auto", "explicit", "implicit")[i % 3])
        if i == 5:
            kw["limits"] = StateLimits(state_abs_max={"psi": 0.021, "delta": 0.05})  # stops early
        opts.append(SimulationOptions(**kw))
    batched = simulate_many(m, P, opts)
    assert batched[5].status == "state-limit"
    for p, o, b in zip(P, opts, batched, strict=True):
        _same(simulate(m, p, o), b)


def test_runs_beyond_the_small_angles_equal_scalar_runs(compiled):
    """Runs that start at a torsion beyond pi/4 (where the small-angle lane f flags its lanes and
    the driver evaluates them with the full kernels) share lanes with small-angle runs; each
    equals its scalar run bit for bit."""
    m = compiled("coulomb9")
    P = _grid(m, [30.0, 80.0], [5e4, 1.5e5])
    P = np.concatenate([P, P, P])
    opts = [SimulationOptions(t_end=1.0, window=0.5, psi0=0.9 if i % 3 == 0 else 0.02)
            for i in range(len(P))]
    for p, o, b in zip(P, opts, simulate_many(m, P, opts), strict=True):
        _same(simulate(m, p, o), b)


def test_simulate_many_checks_its_inputs(compiled):
    m = compiled("nonlinear5")
    with pytest.raises(ValueError, match="parameter rows"):
        simulate_many(m, np.zeros((2, m.n_params + 1)))
    with pytest.raises(ValueError, match="2 options for 3"):
        simulate_many(m, np.tile(m.param_vector(), (3, 1)), [SimulationOptions()] * 2)
    assert simulate_many(m, np.zeros((0, m.n_params))) == []
    with pytest.raises(ValueError, match=r"x0 has shape \(1, 5\), 2 runs"):
        simulate_many(m, np.tile(m.param_vector(), (2, 1)), x0=np.zeros((1, 5)))


def test_runs_continued_from_their_end_states_in_lanes(compiled):
    """simulate_many from given start states (runs continued where others ended, as the
    atlas's probes do): each equals simulate from the same state, and a continued run ends
    where one run of the whole length does, within the integrator's tolerance."""
    m = compiled("nonlinear9")
    P = _grid(m, [20.0, 60.0, 90.0], [5e4, 1.5e5])
    first = SimulationOptions(t_end=2.0, window=1.0)
    ends = np.array([r.x[:, -1] for r in simulate_many(m, P, first)])
    rest = SimulationOptions(t_end=1.5, window=1.0)
    continued = simulate_many(m, P, rest, x0=ends)
    for p, x, b in zip(P, ends, continued, strict=True):
        _same(simulate(m, p, rest, x0=x), b)
    whole = simulate_many(m, P, SimulationOptions(t_end=3.5, window=1.0))
    for w, b in zip(whole, continued, strict=True):
        np.testing.assert_allclose(b.x[:, -1], w.x[:, -1], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("n, workers, lanes, expect", [
    (100, 2, 8, 32),      # a small map: at least 4 lane fills per task
    (36, 2, 8, 18),       # ... but every worker gets a task
    (2500, 2, 8, MAX_CHUNK),
    (5, 4, 8, 2),
    (1000, 2, 1, 63),     # no lanes: ~8 tasks per worker
])
def test_auto_chunk_size(n, workers, lanes, expect):
    assert auto_chunk_size(n, workers, lanes) == expect


def test_fewer_runs_than_lanes_use_the_lanes_and_equal_scalar_runs(compiled):
    """Four starts at one point (a multi-start run: fewer runs than an AVX-512 unit's 8 lanes):
    the unused columns do not disturb the used ones."""
    m = compiled("nonlinear9")
    p = m.param_vector(V=60.0, Fz=1.5e5)
    opts = [SimulationOptions(t_end=3.0, window=1.0, psi0=a, delta0=d)
            for a, d in [(0.01, 0.0), (0.05, 0.0), (0.2, 0.0), (0.01, 0.01)]]
    for o, b in zip(opts, simulate_many(m, np.tile(p, (4, 1)), opts), strict=True):
        _same(simulate(m, p, o), b)


def test_sample_blocks_are_reused_only_when_no_result_holds_them(compiled):
    """run_many's results are views into one sample block per batch; the next batch reuses the
    block only when no result refers to it: results kept stay intact, dropped ones free it."""
    m = compiled("nonlinear5")
    opts = SimulationOptions(t_end=1.0, window=0.5)
    P = np.array([m.param_vector(V=v, Fz=f) for v in (20.0, 60.0) for f in (3e4, 1.2e5)])
    kept = simulate_many(m, P, opts)
    copies = [(r.x.copy(), r.y.copy()) for r in kept]
    other = simulate_many(m, P[::-1], opts)          # the kept block is in use: a new one
    assert other[0].x.base is not kept[0].x.base
    for r, (x, y) in zip(kept, copies, strict=True):
        np.testing.assert_array_equal(r.x, x)
        np.testing.assert_array_equal(r.y, y)
    block = id(other[0].x.base)                      # (the pool keeps it: the id stays its own)
    del other, r
    again = simulate_many(m, P, opts)                # that one is free now: reused
    assert id(again[0].x.base) == block
    for r, (x, y) in zip(again, copies, strict=True):
        np.testing.assert_array_equal(r.x, x)
        np.testing.assert_array_equal(r.y, y)


def test_runs_that_keep_a_few_outputs_equal_full_runs(compiled):
    """simulate_many(outputs=...) (a map's runs: the metrics' outputs and the limited ones)
    evaluates only those at the samples: the run, its kept outputs and its metrics equal the
    run that keeps all 16, bit for bit; an output limit reached is reported by its name."""
    from nlgshimmy.analysis.nonlinear.metrics import METRIC_OUTPUTS

    m = compiled("coulomb9")
    P = _grid(m, [20.0, 72.9], [5e4, 2e5])
    opts = SimulationOptions(t_end=4.0, window=1.0)
    names = list(m.output_names)
    for full, few in zip(simulate_many(m, P, opts), simulate_many(m, P, opts, outputs=METRIC_OUTPUTS),
                         strict=True):
        assert few.output_names == ["lg", "gas_margin"] and few.y.shape == (2, full.t.size)
        assert few.output_units == [m.entry.output_units[names.index(k)] for k in few.output_names]
        assert few.counters == full.counters and few.status == full.status
        np.testing.assert_array_equal(few.x, full.x)
        np.testing.assert_array_equal(few.y, full.y[[names.index("lg"), names.index("gas_margin")]])
        np.testing.assert_array_equal(few.metrics().values(), full.metrics().values())
    tight = SimulationOptions(t_end=4.0, window=1.0,
                              limits=StateLimits(output_min={"gas_margin": 0.99, "F_tyre": -1.0}))
    full, few = (simulate_many(m, P[:1], tight, outputs=o)[0] for o in (None, ["delta_star"]))
    assert few.output_names == ["delta_star", "F_tyre", "gas_margin"]
    assert full.status == few.status == "state-limit" and "output gas_margin reached" in few.message
    assert few.message == full.message and few.t_stop == full.t_stop
    with pytest.raises(ValueError, match=r"outputs: \['nope'\] are not outputs of coulomb9"):
        simulate_many(m, P[:1], opts, outputs=["nope"])
