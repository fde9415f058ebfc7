"""Nonlinear time integration of a compiled model (the paper's shimmy protocol).

The paper's protocol is the default: inputs V and Fz are steps (constant parameters), 30 s
of simulated time, psi(0) = 0.02 rad, every other state at the static equilibrium. The
default integrator is the model library's generated run routine (:mod:`.run_driver`: a
whole run in C, Dormand-Prince 5(4) with dense output, switching layers, an implicit pair
for stiff stretches); CVODES (CasADi) on the compiled ``dae`` external stays as the
reference (``integrator="cvodes"``). Chosen by measurement (``bench/bench_simulate.py``,
``docs/simulation.md``).

Samples are kept only where the metrics need them: ``sample_rate`` (1 kHz) over the last
``window`` seconds, plus a coarse ``monitor_rate`` record before it (or the whole history at
``sample_rate`` with ``record="full"``). The run is split into segments; after each one the
samples are checked against :class:`StateLimits`, so a run that diverges, fails or leaves
the model's valid range stops early and ends with a status, never with NaN samples.
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import casadi as ca
import numpy as np

from ..compiled import CompiledModel
from .history import SimulationResult

#: initial states of :func:`initial_state` (SimulationOptions.start)
START_MODES = ("paper", "static")
INTEGRATORS = ("generated", "cvodes")
STIFFNESS = ("auto", "explicit", "implicit")
#: states whose absolute tolerance is ``SimulationOptions.stroke_abstol``
STROKE_STATES = ("eta", "eta_dot")
#: states whose extrema the generated driver refines for the metrics
EXTREMA_STATES = ("psi", "delta", "beta", "eta")

#: default bound on the memory of the samples one run keeps [bytes] (``simulate --max-memory``)
DEFAULT_MAX_MEMORY = 2e9
#: wall-clock seconds before a run's progress bar appears (short runs show none)
PROGRESS_DELAY = 2.0


class MemoryLimitError(ValueError):
    """A run would keep more samples than the memory limit allows (refused before it starts)."""

#: default bounds |state| <= value (rad, m); applied to the states a model has
DEFAULT_STATE_ABS_MAX = {"psi": 1.0, "delta": 0.5, "beta": 0.5, "lambda": 1.0}
#: default lower bounds on outputs (e.g. the gas spring's margin to full stroke, m)
DEFAULT_OUTPUT_MIN = {"gas_margin": 0.0}


@dataclass(frozen=True)
class StateLimits:
    """Valid range of a run: ``|x_name| <= state_abs_max[name]`` and ``y_name > output_min[name]``.

    A sample beyond ``divergence_factor`` times a state bound, or not finite, counts as
    ``diverged``; beyond the bound only, as ``state-limit``. Names the model lacks are ignored.
    """

    state_abs_max: dict = field(default_factory=lambda: dict(DEFAULT_STATE_ABS_MAX))
    output_min: dict = field(default_factory=lambda: dict(DEFAULT_OUTPUT_MIN))
    divergence_factor: float = 10.0


@dataclass(frozen=True)
class SimulationOptions:
    """Protocol and integrator settings (SI units: s, Hz, rad).

    t_end: simulated time [s]; psi0: initial torsion [rad]; delta0: initial lateral angle
    [rad] added to delta of the start (default 0; a lateral disturbance); start: the initial state of the
    models with a stroke eta (:func:`initial_state`): "paper" (default; strut extended on its
    top-out stop, beta = 0, tyre unloaded, V and Fz applied as steps at t = 0) or "static"
    (static equilibrium; the only start of models without a stroke); window: final window kept at
    ``sample_rate`` for the metrics [s], 0 < window < t_end; monitor_rate: sample rate before the window [Hz];
    record: "window" (default) or "full" (whole history at sample_rate); segment: length of
    the CVODES integration pieces between limit checks [s]; method: CVODES multistep method
    "bdf" or "adams"; reltol, abstol: tolerances (both integrators); max_steps: CVODES: per
    output interval; generated: attempted steps per ``segment`` of simulated time.

    integrator: "generated" (the model library's run routine, default) or "cvodes" (the
    reference). Generated only: stroke_abstol: absolute tolerance of the stroke states eta
    [m] and eta_dot [m/s] (None: abstol); stiffness: "auto" (default: Dormand-Prince,
    switched to the implicit Rosenbrock ROS4 pair while the explicit step is
    stability-limited, e.g. by the orifice damping on the touchdown or by stuck friction),
    "explicit" (Dormand-Prince only) or "implicit" (ROS4 only); layers: step through the
    model's switching layers (False: plain step control); layer_margin: the layer spans
    |s| <= layer_margin w; layer_step: step inside a
    layer as a fraction of its crossing time w / |ds/dt|.
    """

    t_end: float = 30.0
    psi0: float = 0.02
    delta0: float = 0.0
    start: str = "paper"
    window: float = 5.0
    sample_rate: float = 1000.0
    monitor_rate: float = 20.0
    record: str = "window"
    segment: float = 5.0
    method: str = "adams"
    reltol: float = 1e-6
    abstol: float = 1e-8
    max_steps: int = 200_000
    limits: StateLimits = field(default_factory=StateLimits)
    integrator: str = "generated"
    stroke_abstol: float | None = 1e-6
    stiffness: str = "auto"
    layers: bool = True
    layer_margin: float = 2.0
    layer_step: float = 1.0

    def __post_init__(self) -> None:
        _check(self.t_end > 0 and math.isfinite(self.t_end), "t_end", self.t_end, "(0, inf) s")
        # the metrics window must not reach back to the initial condition at t = 0
        _check(0 < self.window < self.t_end, "window", self.window, f"(0, t_end={self.t_end:g}) s")
        _check(self.sample_rate > 0, "sample_rate", self.sample_rate, "(0, inf) Hz")
        _check(self.monitor_rate > 0, "monitor_rate", self.monitor_rate, "(0, inf) Hz")
        _check(self.segment > 0, "segment", self.segment, "(0, inf) s")
        _check(self.record in ("window", "full"), "record", self.record, "'window' or 'full'")
        _check(self.method in ("bdf", "adams"), "method", self.method, "'bdf' or 'adams'")
        _check(0 < self.reltol < 1, "reltol", self.reltol, "(0, 1)")
        _check(0 < self.abstol < 1, "abstol", self.abstol, "(0, 1)")
        _check(abs(self.psi0) < 1.0, "psi0", self.psi0, "(-1, 1) rad")
        _check(abs(self.delta0) < 0.5, "delta0", self.delta0, "(-0.5, 0.5) rad")
        _check(self.start in START_MODES, "start", self.start, " or ".join(map(repr, START_MODES)))
        _check(self.max_steps >= 100, "max_steps", self.max_steps, ">= 100")
        _check(self.integrator in INTEGRATORS, "integrator", self.integrator, " or ".join(INTEGRATORS))
        _check(self.stiffness in STIFFNESS, "stiffness", self.stiffness, ", ".join(STIFFNESS))
        _check(self.stroke_abstol is None or 0 < self.stroke_abstol < 1, "stroke_abstol",
               self.stroke_abstol, "None or (0, 1)")
        _check(0 < self.layer_margin < 100, "layer_margin", self.layer_margin, "(0, 100)")
        _check(0 < self.layer_step <= 10, "layer_step", self.layer_step, "(0, 10]")

    def to_attrs(self) -> dict:
        """Flat dict for file attributes (limits as text)."""
        d = asdict(self)
        d["limits"] = repr(self.limits)
        return d


def _check(ok: bool, name: str, value, valid: str) -> None:
    if not ok:
        raise ValueError(f"simulation option {name} = {value!r} is outside its valid range {valid}")


# --- the integrator -----------------------------------------------------------------------
#: per-thread caches (CasADi integrators and mapped functions keep per-instance work memory:
#: threads of one process, e.g. a dask worker's, must not share them)
_CACHES = threading.local()


def _cache(name: str) -> dict:
    """This thread's cache ``name`` (created empty on first use)."""
    cache = getattr(_CACHES, name, None)
    if cache is None:
        cache = {}
        setattr(_CACHES, name, cache)
    return cache


def _integrator(model: CompiledModel, duration: float, rate: float, opts: SimulationOptions):
    """CVODES integrator over (0, duration] sampled at ``rate`` (autonomous model: reusable)."""
    n = max(1, int(round(duration * rate)))
    key = (model.hash, str(model.library_path), round(duration, 12), n, opts.method,
           opts.reltol, opts.abstol, opts.max_steps)
    integrators = _cache("integrators")
    if key not in integrators:
        grid = np.linspace(duration / n, duration, n)
        cv = {"reltol": opts.reltol, "abstol": opts.abstol, "max_num_steps": opts.max_steps,
              "linear_multistep_method": opts.method}
        integ = ca.integrator("shimmy", "cvodes", model.casadi_function("dae"), 0.0, grid, cv)
        integrators[key] = (integ, grid)
    return integrators[key]


def _segments(opts: SimulationOptions) -> list[tuple[float, float, float]]:
    """(start, duration, rate) pieces covering [0, t_end]; the window at ``sample_rate``."""
    t_win = opts.t_end - opts.window
    pre_rate = opts.sample_rate if opts.record == "full" else opts.monitor_rate
    pieces = []
    t = 0.0
    while t < t_win - 1e-9:
        d = min(opts.segment, t_win - t)
        pieces.append((t, d, pre_rate))
        t += d
    while t < opts.t_end - 1e-9:
        d = min(opts.segment, opts.t_end - t)
        pieces.append((t, d, opts.sample_rate))
        t += d
    return pieces


def _limit_violation(model: CompiledModel, x: np.ndarray, y: np.ndarray, lim: StateLimits):
    """(status, message) of the first violated limit in the samples, or None."""
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return "diverged", "non-finite state or output"
    for name, bound in lim.state_abs_max.items():
        if name in model.state_names:
            peak = float(np.max(np.abs(x[model.state_names.index(name)])))
            if peak > lim.divergence_factor * bound:
                return "diverged", f"|{name}| reached {peak:.3g} > {lim.divergence_factor:g} x {bound:g}"
            if peak > bound:
                return "state-limit", f"|{name}| reached {peak:.3g} > limit {bound:g}"
    for name, lo in lim.output_min.items():
        if name in model.output_names:
            low = float(np.min(y[model.output_names.index(name)]))
            if low <= lo:
                return "state-limit", f"output {name} reached {low:.3g} <= {lo:g}"
    return None


def _near_limits(model: CompiledModel, x: np.ndarray, lim: StateLimits) -> bool:
    """True if a bounded state is past half its bound (a failure there counts as divergence)."""
    return any(abs(x[model.state_names.index(n)]) > 0.5 * b
               for n, b in lim.state_abs_max.items() if n in model.state_names)


def outputs_along(model: CompiledModel, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Model outputs [ny, k] at the samples x [n, k] (one mapped CasADi call); ``p`` is one
    vector [np] shared by all samples or one per sample [np, k] (time-varying inputs)."""
    k = x.shape[1]
    if not model.output_names or k == 0:
        return np.zeros((len(model.output_names), k))
    shared = np.ndim(p) == 1
    key = (str(model.library_path), k, shared)
    out_maps = _cache("out_maps")
    if key not in out_maps:
        out_maps[key] = model.casadi_function("out").map(k, [False, shared], [False])
    return np.asarray(out_maps[key](x, p)).reshape(-1, k)


def initial_state(model: CompiledModel, p: np.ndarray, psi0: float = 0.02,
                  start: str = "paper", delta0: float = 0.0) -> np.ndarray:
    """The initial state of a run [state units], psi(0) = ``psi0`` [rad] in every case, and
    ``delta0`` [rad] added to delta (ValueError if it is not 0 and the model has no delta).

    ``start="static"``, and every model without a stroke state ``eta``: the static
    (straight-rolling) equilibrium with psi set to psi0. ``start="paper"`` for models with a
    stroke (the paper's protocol, inputs as steps at t = 0): every state 0 except psi (and delta), the strut
    extended and resting on its top-out stop (eta where the gas preload balances the stop, a
    fraction of a millimetre below 0), beta = 0, and, in the airframe-loaded models, the heave
    zeta where the tyre just touches the ground unloaded (output ``tyre_deflection`` = 0).
    """
    if start not in START_MODES:
        raise ValueError(f"start = {start!r} is not one of {START_MODES}")
    names = list(model.state_names)
    if delta0 and "delta" not in names:
        raise ValueError(f"delta0 = {delta0:g} rad: model {model.name} has no lateral state delta")
    if start == "static" or "eta" not in names:
        x0 = equilibrium_state(model, p)
        x0[model.state_index("psi")] += psi0
        if delta0:
            x0[names.index("delta")] += delta0
        return x0
    x0 = np.zeros(model.n_states)
    x0[model.state_index("psi")] = psi0
    if delta0:
        x0[names.index("delta")] = delta0
    x0[names.index("eta")] = _topout_rest_stroke(model, p, x0)
    if "zeta" in names and "tyre_deflection" in model.output_names:
        d_t = model.outputs(x0, p)[model.output_names.index("tyre_deflection")]
        x0[names.index("zeta")] -= d_t  # d_t grows one to one with the heave zeta
    return x0


def _topout_rest_stroke(model: CompiledModel, p: np.ndarray, x: np.ndarray) -> float:
    """Stroke [m] where the unloaded strut rests on its top-out stop: the zero of the model's
    outputs F_topout - F_gas in eta (secant steps from eta = 0; the stop is stiff, so this
    is a fraction of a millimetre below 0). 0 for a model without these outputs."""
    names = model.output_names
    if "F_gas" not in names or "F_topout" not in names:
        return 0.0
    i_gas, i_top, i_eta = names.index("F_gas"), names.index("F_topout"), model.state_index("eta")
    x = np.array(x, dtype=float)

    def balance(eta: float) -> float:
        x[i_eta] = eta
        y = model.outputs(x, p)
        return float(y[i_top] - y[i_gas])

    a, b = 0.0, -1e-6
    fa, fb = balance(a), balance(b)
    for _ in range(60):
        if fb == fa or abs(fb) < 1e-9:
            break
        a, b, fa = b, b - fb * (b - a) / (fb - fa), fb
        fb = balance(b)
    return b


def equilibrium_state(model: CompiledModel, p: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """Straight-rolling (static) equilibrium [state units]: ``analysis.linear.equilibrium`` Newton,
    residual max|f| <= tol (relative to max(1, |f(guess)|))."""
    from ..linear.equilibrium import solve_equilibrium

    return solve_equilibrium(model, p, tol=tol)


def history_bytes(model: CompiledModel, opts: SimulationOptions) -> int:
    """Memory [B] of the samples a run keeps: samples x (time + states + outputs) x 8 B, with
    samples = (t_end - window) x pre-window rate + window x sample_rate + 1."""
    pre_rate = opts.sample_rate if opts.record == "full" else opts.monitor_rate
    samples = (opts.t_end - opts.window) * pre_rate + opts.window * opts.sample_rate + 1
    return int(math.ceil(samples)) * (1 + model.n_states + len(model.output_names)) * 8


def check_memory(model: CompiledModel, opts: SimulationOptions,
                 max_memory: float = DEFAULT_MAX_MEMORY) -> None:
    """MemoryLimitError (saying why) if the run's samples (:func:`history_bytes`) exceed
    ``max_memory`` [B]."""
    need = history_bytes(model, opts)
    if need > max_memory:
        per_s = need / opts.t_end
        raise MemoryLimitError(
            f"t_end = {opts.t_end:g} s would keep {need / 1e6:.4g} MB of samples ({opts.record} record: "
            f"{1 + model.n_states + len(model.output_names)} values x 8 B per sample, about "
            f"{per_s / 1e3:.3g} kB per simulated second), more than the limit max_memory = "
            f"{max_memory / 1e6:g} MB; shorten t_end (at most ~{max_memory / per_s:.3g} s) or raise "
            f"the limit")


def simulate(model: CompiledModel, p, options: SimulationOptions | None = None,
             x0=None, inputs=None, max_memory: float = DEFAULT_MAX_MEMORY,
             progress: bool = False) -> SimulationResult:
    """Integrate ``model`` at parameters ``p`` [np] from ``x0`` (default: :func:`initial_state`).

    ``inputs`` (an :class:`~.inputs.InputSchedule`) makes the parameters it names
    piecewise-linear in time (the others stay at ``p``); the default start is then the static
    equilibrium at the inputs of t = 0, and ``result.p`` holds the parameters at t = 0.
    With the generated integrator the run routine interpolates the schedule itself (any object
    with ``t`` [k] s increasing, ``names`` and ``values`` [k, m] works) and never steps across
    a knot.
    Returns a :class:`SimulationResult`; never raises on integration trouble (see status).
    Refuses (:class:`MemoryLimitError`) a run whose samples would exceed ``max_memory`` [B]
    (:func:`check_memory`). ``progress``: a tqdm bar of simulated time on stderr (shown only
    for runs longer than PROGRESS_DELAY = 2 s of wall time).
    """
    opts = options or SimulationOptions()
    check_memory(model, opts, max_memory)
    p = np.asarray(p, dtype=float)
    if p.shape != (model.n_params,):
        raise ValueError(f"parameter vector has shape {p.shape}, {model.name} needs ({model.n_params},)")
    counters = dict.fromkeys(("steps", "f_evals", "rejected", "jac_evals"), 0)
    advance = _step_input_advance(model, p, opts, counters)
    if inputs is not None and opts.integrator == "generated":
        from .inputs import schedule_params

        p = _params_at_start(model, schedule_params(model, p, inputs), inputs)
    elif inputs is not None:
        from .inputs import ScheduleStepper

        stepper = ScheduleStepper(model, p, inputs, opts, counters)
        advance, p = stepper.advance, stepper.params(0.0)
    if x0 is None:
        try:
            x = initial_state(model, p, opts.psi0, opts.start, opts.delta0)
        except (RuntimeError, np.linalg.LinAlgError) as exc:  # no static equilibrium: no run
            return _not_started(model, p, opts, f"no static equilibrium: {exc}")
    else:
        x = np.asarray(x0, dtype=float).copy()
    if x.shape != (model.n_states,):
        raise ValueError(f"x0 has shape {x.shape}, {model.name} needs ({model.n_states},)")
    if opts.integrator == "generated":  # one call: the bar (runs > 2 s only) jumps at the end
        bar = _progress_bar(opts, progress)
        result = _simulate_generated(model, p, x, opts, inputs)
        bar.update(result.t_stop)
        bar.close()
        return result
    ts, xs, ys_all = [np.zeros(1)], [x[:, None]], [outputs_along(model, x[:, None], p)]
    status, message, t_stop = "ok", "", 0.0
    bar = _progress_bar(opts, progress)
    for start, dur, rate in _segments(opts):
        try:
            times, seg, pseg = advance(x, start, dur, rate)
        except RuntimeError as exc:
            status = "diverged" if _near_limits(model, xs[-1][:, -1], opts.limits) else "failed"
            message = f"CVODES stopped in [{start:g}, {start + dur:g}] s: {_first_line(exc)}"
            break
        ys = outputs_along(model, seg, pseg)
        bad = _limit_violation(model, seg, ys, opts.limits)
        ts.append(times)
        xs.append(seg)
        ys_all.append(ys)
        t_stop = start + dur
        bar.update(dur)
        if bad:
            status, message = bad
            break
        x = seg[:, -1].copy()
    bar.close()
    t = np.concatenate(ts)
    xall = np.concatenate(xs, axis=1)
    keep = np.all(np.isfinite(xall), axis=0)
    t, xall, yall = t[keep], xall[:, keep], np.concatenate(ys_all, axis=1)[:, keep]
    return SimulationResult(model.name, list(model.state_names), list(model.output_names), t, xall,
                            yall, status, float(t_stop),
                            opts.t_end - opts.window, message, p.copy(), list(model.param_names), opts,
                            inputs=inputs, **_model_info(model), integrator="cvodes", counters=counters)


def _step_input_advance(model: CompiledModel, p: np.ndarray, opts: SimulationOptions,
                        counters: dict | None = None):
    """advance(x, start, duration, rate) -> (times, states, p) for constant parameters ``p``;
    adds CVODES' statistics to ``counters`` (steps, f_evals, rejected, jac_evals)."""
    def advance(x: np.ndarray, start: float, duration: float, rate: float):
        integ, grid = _integrator(model, duration, rate, opts)
        xf = np.asarray(integ(x0=x, p=p)["xf"])
        add_cvodes_stats(counters, integ)
        return start + grid, xf, p

    return advance


def add_cvodes_stats(counters: dict | None, integ) -> None:
    """Add the statistics of the last call of a CVODES ``integ`` to ``counters`` (steps,
    f_evals, rejected = error-test failures, jac_evals = linear-solver setups)."""
    if counters is None:
        return
    st = integ.stats()
    for key, name in (("steps", "nsteps"), ("f_evals", "nfevals"), ("rejected", "netfails"),
                      ("jac_evals", "nlinsetups")):
        counters[key] += int(st.get(name, 0))


def _params_at_start(model: CompiledModel, p: np.ndarray, inputs) -> np.ndarray:
    """``p`` with the scheduled parameters at t = 0 (duck-typed schedule: t, names, values)."""
    from .run_driver import schedule_arrays

    knots, idx, vals = schedule_arrays(model, inputs)
    p = p.copy()
    p[idx] = [np.interp(0.0, knots, vals[:, j]) for j in range(idx.size)]
    return p


def sample_times(opts: SimulationOptions) -> np.ndarray:
    """The output grid [s]: t = 0, ``monitor_rate`` (or ``sample_rate`` with record="full")
    before the window, ``sample_rate`` in it (the CVODES path's segment grids, joined)."""
    pieces = [np.zeros(1)]
    for start, dur, rate in _segments(opts):
        k = max(1, int(round(dur * rate)))
        pieces.append(start + np.linspace(dur / k, dur, k))
    return np.concatenate(pieces)


def sampled_output_indices(model: CompiledModel, opts: SimulationOptions,
                           outputs: Sequence[str] | None) -> tuple[int, ...] | None:
    """The model's output indices a run keeps: ``outputs`` (names) and those with a limit in
    ``opts.limits.output_min``, in the model's order; None for all (``outputs`` None)."""
    if outputs is None:
        return None
    names = model.output_names
    unknown = [o for o in outputs if o not in names]
    if unknown:
        raise ValueError(f"outputs: {unknown} are not outputs of {model.name}; it has {names}")
    keep = set(outputs) | {o for o in opts.limits.output_min if o in names}
    return tuple(i for i, o in enumerate(names) if o in keep)


def _driver_settings(model: CompiledModel, opts: SimulationOptions, outputs: tuple[int, ...] | None = None):
    """The run routine's settings for ``opts`` (tolerances, limits, samples, extrema), sampling
    the outputs of index ``outputs`` (None: all)."""
    from . import run_driver

    names = model.state_names
    atol = np.full(model.n_states, opts.abstol)
    if opts.stroke_abstol is not None:
        for s in STROKE_STATES:
            if s in names:
                atol[names.index(s)] = opts.stroke_abstol
    lim = opts.limits
    xmax = np.full(model.n_states, np.inf)
    for name, bound in lim.state_abs_max.items():
        if name in names:
            xmax[names.index(name)] = bound
    kept = list(model.output_names) if outputs is None else [model.output_names[i] for i in outputs]
    ymin = np.full(max(len(kept), 1), -np.inf)
    for name, lo in lim.output_min.items():
        if name in kept:
            ymin[kept.index(name)] = lo
    ext = tuple(names.index(s) for s in EXTREMA_STATES if s in names)
    n_pieces = max(1, math.ceil(opts.t_end / opts.segment - 1e-9))
    return run_driver.DriverSettings(
        t_end=opts.t_end, rtol=opts.reltol, atol=atol, max_steps=opts.max_steps * n_pieces,
        stiff_mode=opts.stiffness, layers=opts.layers, layer_margin=opts.layer_margin,
        layer_step=opts.layer_step, t_samples=sample_times(opts), x_abs_max=xmax,
        divergence_factor=lim.divergence_factor, y_min=ymin, ext_states=ext,
        ext_t0=opts.t_end - opts.window, ext_cap=int(opts.window * 4000) + 64, outputs=outputs)


def _generated_result(model: CompiledModel, p: np.ndarray, r, opts: SimulationOptions, settings,
                      inputs=None) -> SimulationResult:
    names = model.state_names
    message = _driver_message(model, r, opts, settings)
    extrema = {names[i]: v for i, v in r.extrema.items()}
    kept = None if settings.outputs is None else list(settings.outputs)
    return SimulationResult(model.name, list(names), _pick(list(model.output_names), kept), r.t, r.x, r.y,
                            r.status, r.t_stop, opts.t_end - opts.window, message, p.copy(),
                            list(model.param_names), opts,
                            inputs=inputs if hasattr(inputs, "at") else None, **_model_info(model, kept),
                            integrator="generated",
                            counters=r.counters, extrema=extrema)


def _pick(values: list, index: list[int] | None) -> list:
    return values if index is None else [values[i] for i in index]


def _simulate_generated(model: CompiledModel, p: np.ndarray, x0: np.ndarray, opts: SimulationOptions,
                        inputs) -> SimulationResult:
    """One call of the library's run routine (:mod:`.run_driver`)."""
    from . import run_driver

    settings = _driver_settings(model, opts)
    r = run_driver.run(model, p, x0, settings, inputs)
    return _generated_result(model, p, r, opts, settings, inputs)


def simulate_many(model: CompiledModel, P, options=None,
                  max_memory: float = DEFAULT_MAX_MEMORY, x0=None,
                  outputs: Sequence[str] | None = None) -> list[SimulationResult]:
    """:func:`simulate` at each row of P [k, np] from its default start, or from row i of
    ``x0`` [k, n] (the states, SI units; e.g. where earlier runs ended); ``options``: one
    SimulationOptions for every row or a sequence of k (e.g. one per start). The runs of the
    generated integrator advance together in SIMD lanes (:func:`.run_driver.run_many`): each
    result is the one :func:`simulate` gives, bit for bit. Rows with the CVODES integrator run
    one :func:`simulate` each. ``max_memory`` [B] bounds each run's samples. ``outputs``: the
    names of the outputs the generated runs keep (with those that have a limit; e.g.
    metrics.METRIC_OUTPUTS for a map), None for all; the others are not evaluated."""
    from . import run_driver

    P = np.atleast_2d(np.asarray(P, dtype=float))
    if P.shape[1:] != (model.n_params,):
        raise ValueError(f"parameter rows have shape {P.shape[1:]}, {model.name} needs ({model.n_params},)")
    if options is None or isinstance(options, SimulationOptions):
        options = [options or SimulationOptions()] * len(P)
    options = list(options)
    if len(options) != len(P):
        raise ValueError(f"simulate_many: {len(options)} options for {len(P)} parameter rows")
    if x0 is not None:
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
        if x0.shape != (len(P), model.n_states):
            raise ValueError(f"x0 has shape {x0.shape}, {len(P)} runs of {model.name} need "
                             f"({len(P)}, {model.n_states})")
    results: list[SimulationResult | None] = [None] * len(P)
    rows, starts, settings, known = [], [], [], {}
    for i, (p, opts) in enumerate(zip(P, options, strict=True)):
        if opts.integrator != "generated":
            results[i] = simulate(model, p, opts, max_memory=max_memory,
                                  x0=None if x0 is None else x0[i])
            continue
        if id(opts) not in known:
            check_memory(model, opts, max_memory)
            known[id(opts)] = _driver_settings(model, opts, sampled_output_indices(model, opts, outputs))
        try:
            starts.append(initial_state(model, p, opts.psi0, opts.start, opts.delta0)
                          if x0 is None else x0[i].copy())
        except (RuntimeError, np.linalg.LinAlgError) as exc:  # no static equilibrium: no run
            results[i] = _not_started(model, p, opts, f"no static equilibrium: {exc}")
            continue
        rows.append(i)
        settings.append(known[id(opts)])
    runs = run_driver.run_many(model, P[rows], np.reshape(starts, (len(rows), model.n_states)), settings)
    for i, r, s in zip(rows, runs, settings, strict=True):
        results[i] = _generated_result(model, P[i], r, options[i], s)
    return results


def _driver_message(model: CompiledModel, r, opts: SimulationOptions, s) -> str:
    """Text of a non-ok status of the generated run routine (the CVODES path's wording)."""
    if r.status == "ok":
        return ""
    lim, names, where = opts.limits, model.state_names, f"at t = {r.t_stop:.6g} s"
    reason = r.reason
    if reason == "nonfinite":
        return ("f is not finite at the initial state" if r.which == -3
                else f"non-finite state or output {where}")
    if reason == "state-diverged":
        bound = lim.state_abs_max[names[r.which]]
        return f"|{names[r.which]}| reached {r.value:.3g} > {lim.divergence_factor:g} x {bound:g} {where}"
    if reason == "state-limit":
        bound = lim.state_abs_max[names[r.which]]
        return f"|{names[r.which]}| reached {r.value:.3g} > limit {bound:g} {where}"
    if reason == "output-limit":
        name = model.output_names[r.which]
        return f"output {name} reached {r.value:.3g} <= {lim.output_min[name]:g} {where}"
    if reason == "max-steps":
        return (f"integrator stopped {where}: step limit of {s.max_steps} attempted steps reached "
                f"(max_steps = {opts.max_steps} per {opts.segment:g} s segment)")
    if reason == "step-underflow":
        return (f"integrator stopped {where}: step size underflow (f not finite or the error test "
                f"failing at every step size)")
    if reason == "no-memory":
        return "integrator could not allocate its work memory"
    return f"integrator stopped {where} ({reason})"


def _progress_bar(opts: SimulationOptions, show: bool):
    from tqdm import tqdm

    return tqdm(total=opts.t_end, unit="s", desc="simulated", disable=not show, delay=PROGRESS_DELAY,
                bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}<{remaining}]", file=sys.stderr)


def _not_started(model: CompiledModel, p: np.ndarray, opts: SimulationOptions, why: str) -> SimulationResult:
    x = model.equilibrium_guess(p)[:, None]
    return SimulationResult(model.name, list(model.state_names), list(model.output_names), np.zeros(1), x,
                            outputs_along(model, x, p), "failed", 0.0, opts.t_end - opts.window, why,
                            p.copy(), list(model.param_names), opts, **_model_info(model),
                            integrator=opts.integrator)


def _model_info(model: CompiledModel, outputs: list[int] | None = None) -> dict[str, list[str]]:
    """state_units / output_units / state and output descriptions (from its manifest; of the
    outputs of index ``outputs``, None: all), model_hash and family of a compiled model."""
    entry = getattr(model, "entry", None)
    units = list(getattr(entry, "output_units", []) or [])
    texts = list(getattr(entry, "output_descriptions", []) or [])
    return {"state_units": list(getattr(model, "state_units", [])),
            "output_units": _pick(units, outputs) if units else units,
            "model_hash": getattr(model, "hash", ""), "family": getattr(model, "family", ""),
            "state_descriptions": list(getattr(entry, "state_descriptions", []) or []),
            "output_descriptions": _pick(texts, outputs) if texts else texts}


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    for line in reversed(text):
        if "returned" in line or "CV_" in line:
            return line.strip()
    return text[-1] if text else type(exc).__name__
