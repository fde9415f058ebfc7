"""The generated run routine: a whole simulation in C, called once per run (ctypes).

Every model library contains ``nlg_run`` (``codegen/run_driver.c``): an embedded
Dormand-Prince 5(4) pair with PI step control, per-state tolerances and dense output, a
Rosenbrock ROS4 4(3) pair for stiff stretches, the model's switching layers, the samples of the
metrics window, the extrema of the tracked states refined on the dense output, the state and
output limit checks and the counters. Python only prepares arrays and reads the results:
no Python or CasADi runs inside the integration. ctypes releases the GIL during the call and
the routine keeps no static state, so threads can run points in parallel.
"""

from __future__ import annotations

import ctypes
import math
import sys
import threading
from dataclasses import dataclass, field

import numpy as np

from .history import STATUSES  # C status code i is STATUSES[i]

_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)
_L = ctypes.POINTER(ctypes.c_long)

STIFF_MODES = {"explicit": 0, "auto": 1, "implicit": 2}
#: why a run stopped early: C reason code i is REASONS[i] (run_driver.c's R_* enum)
REASONS = ("none", "nonfinite", "state-diverged", "state-limit", "output-limit", "max-steps",
           "step-underflow", "no-memory", "bad-input")
#: counters returned with every run, in this order
COUNTER_NAMES = ("steps", "f_evals", "rejected", "layer_crossings", "jac_evals", "stiff_steps",
                 "stiff_switches", "layer_rejects", "sw_evals")


class _Run(ctypes.Structure):
    _fields_ = [
        ("n", ctypes.c_int), ("np", ctypes.c_int), ("ny", ctypes.c_int), ("nsw", ctypes.c_int),
        ("t0", ctypes.c_double), ("t_end", ctypes.c_double), ("h0", ctypes.c_double),
        ("hmax", ctypes.c_double), ("rtol", ctypes.c_double), ("atol", _D),
        ("max_steps", ctypes.c_long), ("stiff_mode", ctypes.c_int), ("layers", ctypes.c_int),
        ("layer_margin", ctypes.c_double), ("layer_step", ctypes.c_double),
        ("n_samples", ctypes.c_long), ("t_samples", _D), ("x_samples", _D), ("y_samples", _D),
        ("y_index", _I),
        ("x_abs_max", _D), ("divergence_factor", ctypes.c_double), ("y_min", _D),
        ("n_ext", ctypes.c_int), ("ext_index", _I), ("ext_t0", ctypes.c_double),
        ("ext_cap", ctypes.c_long), ("ext_t", _D), ("ext_x", _D), ("ext_count", _L),
        ("n_knots", ctypes.c_int), ("n_sched", ctypes.c_int), ("knot_t", _D),
        ("sched_index", _I), ("sched_values", _D),
        ("steps", ctypes.c_long), ("rejected", ctypes.c_long), ("f_evals", ctypes.c_long),
        ("jac_evals", ctypes.c_long), ("sw_evals", ctypes.c_long),
        ("layer_crossings", ctypes.c_long), ("layer_rejects", ctypes.c_long),
        ("stiff_steps", ctypes.c_long), ("stiff_switches", ctypes.c_long),
        ("n_samples_done", ctypes.c_long), ("t_stop", ctypes.c_double), ("h_last", ctypes.c_double),
        ("status", ctypes.c_int), ("reason", ctypes.c_int), ("which", ctypes.c_int),
        ("value", ctypes.c_double),
    ]


_LIBS: dict = {}
_LOCK = threading.Lock()


class DriverError(RuntimeError):
    """The model library has no (or an incompatible) run routine: rebuild it."""


def _library(model):
    path = str(getattr(model, "run_library_path", model.library_path))
    with _LOCK:
        if path not in _LIBS:
            lib = ctypes.CDLL(path)
            try:
                fn = lib.nlg_run
            except AttributeError:
                raise DriverError(f"{model.name}: library {path} has no run routine; run "
                                  f"`nlgshimmy regenerate --model {model.name} --force`") from None
            lib.nlg_run_struct_size.restype = ctypes.c_long
            if lib.nlg_run_struct_size() != ctypes.sizeof(_Run):
                raise DriverError(f"{model.name}: run routine of {path} does not match this "
                                  f"nlgshimmy (struct size); run `nlgshimmy regenerate --force`")
            fn.argtypes = [ctypes.POINTER(_Run), _D, _D]
            fn.restype = ctypes.c_int
            try:
                batch = lib.nlg_run_batch
            except AttributeError:
                raise DriverError(f"{model.name}: library {path} has no batched run routine; run "
                                  f"`nlgshimmy regenerate --model {model.name} --force`") from None
            batch.argtypes = [ctypes.POINTER(_Run), ctypes.c_long, _D, _D]
            batch.restype = ctypes.c_long
            lib.nlg_batch_lanes.restype = ctypes.c_int
            _LIBS[path] = lib
        return _LIBS[path]


@dataclass
class DriverSettings:
    """Everything the C routine needs besides x0 and p (SI units: s, state units)."""

    t_end: float
    rtol: float
    atol: np.ndarray                 # [n]
    max_steps: int
    stiff_mode: str = "auto"
    layers: bool = True
    layer_margin: float = 2.0
    layer_step: float = 0.5
    t_samples: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x_abs_max: np.ndarray | None = None  # [n], inf: unbounded
    divergence_factor: float = 10.0
    y_min: np.ndarray | None = None      # [ny] (of the sampled outputs), -inf: unbounded
    outputs: tuple[int, ...] | None = None  # the model's outputs sampled, by index (None: all)
    ext_states: tuple[int, ...] = ()
    ext_t0: float = math.inf
    ext_cap: int = 0
    hmax: float = 0.0                    # 0: no limit
    h0: float = 0.0                      # 0: automatic


@dataclass
class DriverResult:
    """Raw results: samples up to the stop, extrema per tracked state, status and counters."""

    t: np.ndarray
    x: np.ndarray                    # [n, k]
    y: np.ndarray                    # [ny, k] the sampled outputs (DriverSettings.outputs)
    status: str
    reason: str                      # one of REASONS
    which: int
    value: float
    t_stop: float
    counters: dict
    extrema: dict                    # state index -> (t [m], value [m]); absent on overflow


def _ptr(a: np.ndarray | None, ctype=_D):
    return None if a is None else a.ctypes.data_as(ctype)


class _Shared:
    """What every run with one DriverSettings shares: its checked arrays (they must outlive the
    calls) and a record holding all but each run's own arrays. A map task's 128 runs share one
    (building the arrays and the record per run took ~2 % of the task's time)."""

    def __init__(self, model, s: DriverSettings):
        n = model.n_states
        nsw = len(getattr(model.entry, "switching_names", []) or [])
        self.n = n
        self.y_index = sampled_outputs(model, s)
        self.ny = ny = len(model.output_names) if self.y_index is None else self.y_index.size
        self.ts = ts = np.ascontiguousarray(s.t_samples, dtype=float)
        self.atol = np.ascontiguousarray(s.atol, dtype=float)
        self.xmax = np.ascontiguousarray(s.x_abs_max if s.x_abs_max is not None else np.full(n, np.inf),
                                         float)
        self.ymin = np.ascontiguousarray(s.y_min if s.y_min is not None else np.full(max(ny, 1), -np.inf),
                                         float)
        self.ext_idx = np.ascontiguousarray(s.ext_states, dtype=np.intc)
        self.cap = cap = max(int(s.ext_cap), 1)
        self.record = _Run(
            n=n, np=model.n_params, ny=ny, nsw=nsw, t0=0.0, t_end=float(s.t_end), h0=float(s.h0),
            hmax=float(s.hmax), rtol=float(s.rtol), atol=_ptr(self.atol), max_steps=int(s.max_steps),
            stiff_mode=STIFF_MODES[s.stiff_mode], layers=int(bool(s.layers)),
            layer_margin=float(s.layer_margin), layer_step=float(s.layer_step), n_samples=ts.size,
            t_samples=_ptr(ts), y_index=_ptr(self.y_index, _I),
            x_abs_max=_ptr(self.xmax), divergence_factor=float(s.divergence_factor),
            y_min=_ptr(self.ymin), n_ext=self.ext_idx.size, ext_index=_ptr(self.ext_idx, _I),
            ext_t0=float(s.ext_t0), ext_cap=cap)


class _Buffers:
    """One run's ``_Run`` record and the arrays it points into (they must outlive the call)."""

    def __init__(self, model, s: DriverSettings, inputs=None, samples=None, shared: _Shared | None = None):
        sh = self.shared = shared or _Shared(model, s)
        k = sh.ts.size
        # samples: (xs [k, n], ys [k, max(ny, 1)]) from run_many's reused block, else the run's own
        if samples is None:
            samples = np.zeros((k, sh.n)), np.zeros((k, max(sh.ny, 1)))
        self.xs, self.ys = samples
        # written before read (the routine zeroes the counts): np.zeros would cost a memset of
        # each run's ~0.6 MB once malloc serves these from its heap (after the first batch)
        self.ext_t = np.empty((max(sh.ext_idx.size, 1), sh.cap))
        self.ext_x = np.empty(self.ext_t.shape)
        self.ext_n = np.zeros(max(sh.ext_idx.size, 1), dtype=np.int_)
        self.record = r = _Run.from_buffer_copy(sh.record)
        r.x_samples, r.y_samples = _ptr(self.xs), _ptr(self.ys)
        r.ext_t, r.ext_x, r.ext_count = _ptr(self.ext_t), _ptr(self.ext_x), _ptr(self.ext_n, _L)
        self.schedule = None
        if inputs is not None:
            self.schedule = knots, idx, vals = schedule_arrays(model, inputs)
            r.n_knots, r.n_sched = knots.size, idx.size
            r.knot_t, r.sched_index, r.sched_values = _ptr(knots), _ptr(idx, _I), _ptr(vals)

    def result(self, r: _Run) -> DriverResult:
        """The results of the finished run ``r`` (this record, or its copy in a batch)."""
        sh, done = self.shared, int(r.n_samples_done)
        extrema = {}
        for e, i in enumerate(sh.ext_idx.tolist()):
            c = int(self.ext_n[e])
            if c <= sh.cap:
                extrema[i] = (self.ext_t[e, :c].copy(), self.ext_x[e, :c].copy())
        counters = {name: int(getattr(r, name)) for name in COUNTER_NAMES}
        # views, not copies: a map's runs write ~1.2 MB of samples each, and copying them (to
        # fresh pages) cost ~1/3 of the page faults of simulate_many (bench/bench_map.py)
        return DriverResult(sh.ts[:done], self.xs[:done].T, self.ys[:done, :sh.ny].T,
                            STATUSES[r.status], REASONS[r.reason], int(r.which), float(r.value),
                            float(r.t_stop), counters, extrema)


def run(model, p: np.ndarray, x0: np.ndarray, s: DriverSettings, inputs=None) -> DriverResult:
    """One run of the generated routine; ``inputs`` (duck-typed: ``t`` [k] s increasing,
    ``names`` parameter names, ``values`` [k, m]) makes those parameters piecewise linear in t."""
    lib = _library(model)
    b = _Buffers(model, s, inputs)
    p = np.ascontiguousarray(p, dtype=float)
    x0 = np.ascontiguousarray(x0, dtype=float)
    lib.nlg_run(ctypes.byref(b.record), _ptr(x0), _ptr(p))
    return b.result(b.record)


def batch_lanes(model) -> int:
    """How many runs the model's run library advances at once in :func:`run_many`: the width
    of its SIMD-lane right-hand side (8 with AVX-512 or AVX2, 1 on other CPUs)."""
    return int(_library(model).nlg_batch_lanes())


def run_many(model, P: np.ndarray, X0: np.ndarray, s) -> list[DriverResult]:
    """Runs at the parameters P [k, np] from the states X0 [k, n] with settings ``s`` (one
    DriverSettings for all, or a sequence of k), in SIMD lanes (:func:`batch_lanes` at a time,
    a finished lane refilled from the queue): one call of the library's ``nlg_run_batch``.
    Each result equals :func:`run`'s for its row bit for bit (the lane right-hand side gives
    the scalar one's bits)."""
    lib = _library(model)
    P = np.ascontiguousarray(P, dtype=float)
    X0 = np.ascontiguousarray(X0, dtype=float)
    k = P.shape[0]
    if P.shape != (k, model.n_params) or X0.shape != (k, model.n_states):
        raise ValueError(f"run_many: P has shape {P.shape} and X0 {X0.shape}; {model.name} needs "
                         f"(k, {model.n_params}) and (k, {model.n_states})")
    settings = [s] * k if isinstance(s, DriverSettings) else list(s)
    if len(settings) != k:
        raise ValueError(f"run_many: {len(settings)} settings for {k} runs")
    if k == 0:
        return []
    shared: dict[int, _Shared] = {}  # by id: the settings objects live through the call
    for si in settings:
        if id(si) not in shared:
            shared[id(si)] = _Shared(model, si)
    runs = [shared[id(si)] for si in settings]
    blocks = _sample_blocks(model, [(sh.ts.size, sh.ny) for sh in runs])
    bufs = [_Buffers(model, si, samples=blk, shared=sh)
            for si, blk, sh in zip(settings, blocks, runs, strict=True)]
    records = (_Run * k)(*(b.record for b in bufs))
    lib.nlg_run_batch(records, ctypes.c_long(k), _ptr(X0), _ptr(P))
    return [b.result(r) for b, r in zip(bufs, records, strict=True)]


_POOL = threading.local()
#: the largest sample block a thread keeps for its next batch [bytes] (a map task's 128 runs at
#: the defaults: ~150 MB)
POOL_MAX_BYTES = 256e6


def sampled_outputs(model, s: DriverSettings) -> np.ndarray | None:
    """The indices of the outputs a run with settings ``s`` samples (np.intc), None for all."""
    if s.outputs is None:
        return None
    idx = np.ascontiguousarray(s.outputs, dtype=np.intc)
    ny = len(model.output_names)
    if idx.ndim != 1 or np.any(idx < 0) or np.any(idx >= ny) or np.unique(idx).size != idx.size:
        raise ValueError(f"DriverSettings.outputs = {s.outputs!r}: distinct output indices in [0, {ny}) "
                         f"of {model.name}'s outputs {model.output_names} are needed")
    return idx


def _sample_blocks(model, sizes: list[tuple[int, int]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each run's sample arrays (xs [k_i, n], ys [k_i, max(ny_i, 1)]) for ``sizes`` [(k_i, ny_i)]
    (samples, sampled outputs) as slices of one block, the block of this thread's previous batch
    when nothing refers to it any more (its results, views into it, are gone) and it is large
    enough, else a new one that is kept for the next.

    A map's runs write ~0.5 MB of samples each: fresh memory for every batch cost page faults
    and the kernel's zeroing of each page (a 512-run batch took 25 % longer than four of 128;
    page faults per run in lanes 138 -> 18-19, bench/bench_map.py). The results' arrays stay views:
    a block in use by any of them is never handed out again."""
    n = model.n_states
    nx = sum(k for k, _ in sizes) * n
    ny = sum(k * max(m, 1) for k, m in sizes)
    cached = getattr(_POOL, "blocks", None)
    xs = ys = None
    if cached is not None and cached[0] == n and cached[1].size >= nx and cached[2].size >= ny:
        # free: referenced only by this cache (2: the cache's tuple and getrefcount's argument;
        # every view, e.g. a result's samples, holds the block as its base and adds one)
        if sys.getrefcount(cached[1]) == 2 and sys.getrefcount(cached[2]) == 2:
            xs, ys = cached[1], cached[2]
    if xs is None:
        xs, ys = np.zeros(nx), np.zeros(ny)
        if xs.nbytes + ys.nbytes <= POOL_MAX_BYTES:  # a larger block is not held after its batch
            _POOL.blocks = (n, xs, ys)
    blocks, ax, ay = [], 0, 0
    for k, m in sizes:
        m = max(m, 1)
        blocks.append((xs[ax:ax + k * n].reshape(k, n), ys[ay:ay + k * m].reshape(k, m)))
        ax, ay = ax + k * n, ay + k * m
    return blocks


def schedule_arrays(model, inputs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(knot times [k], parameter indices [m], values [k, m]) of a time-varying input schedule,
    checked: times finite and strictly increasing, names parameters of the model (an
    ``InputSchedule`` checks its names itself, with its own error)."""
    if hasattr(inputs, "indices_in"):
        inputs.indices_in(model)
    t = np.ascontiguousarray(np.asarray(inputs.t, dtype=float).ravel())
    names = list(inputs.names)
    vals = np.ascontiguousarray(np.asarray(inputs.values, dtype=float).reshape(t.size, len(names)))
    if t.size == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("inputs.t: knot times must be finite and strictly increasing (s)")
    if not np.all(np.isfinite(vals)):
        raise ValueError("inputs.values must be finite")
    unknown = [nm for nm in names if nm not in model.param_names]
    if unknown:
        raise ValueError(f"inputs.names {unknown} are not parameters of {model.name}; "
                         f"it has {model.param_names}")
    idx = np.array([model.param_names.index(nm) for nm in names], dtype=np.intc)
    return t, idx, vals
