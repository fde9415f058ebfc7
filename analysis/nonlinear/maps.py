"""Nonlinear shimmy maps over (V, Fz): every point's metrics and status in one xarray Dataset.

``run_map`` simulates each grid point with the paper's protocol (:mod:`.simulate`), computes
its metrics (:mod:`.metrics`) and returns a :class:`ShimmyMap`. With an output folder it is
resumable: each finished chunk of points is written at once to ``DIR/partial/chunk-*.npz``
(atomic rename), next to ``DIR/partial/spec.json`` (the settings' fingerprint). Every chunk
also carries the fingerprint it was computed with, checked on load: a chunk of other settings
is refused, a corrupt one is named, set aside (``.corrupt``) and recomputed. Running the same
map again computes only the points that are missing or failed and assembles ``DIR/map.nc``,
which is identical to the result of an uninterrupted run. A lock on ``DIR``
(:mod:`.folder_lock`) keeps a second run off the same folder. Chunks run serially, on local
processes or on dask (:mod:`.sweep_backends`), with a tqdm progress bar (points and rate).

With extra ``starts`` (:mod:`.attractors`) every point is run from the map's own start (the
paper's psi0, first) and from each extra start; the map keeps the first start's metrics and
class as before and adds, on a ``start`` dimension, every start's outcome and the index of
the distinct attractor it reached, and on an ``attractor`` dimension each attractor's class,
amplitudes and frequency (``n_attractors`` per point; more than one: multistable). A point is
finished (resume) when all of its starts are; one failed start makes it retried.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import uuid
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..compiled import CompiledModel
from .attractors import AttractorTolerance, Start, attractor_arrays, with_primary
from .file_attrs import common_attrs, flat_attrs, options_from_attrs
from .history import STATUSES
from .metrics import (
    CLASSES,
    METRIC_DESCRIPTIONS,
    METRIC_NAMES,
    METRIC_OUTPUTS,
    METRIC_UNITS,
    NO_SHIMMY,
    MetricOptions,
)
from .run_driver import COUNTER_NAMES, batch_lanes
from .simulate import SimulationOptions, simulate_many
from .sweep_backends import ChunkFailure, make_backend

MAP_FILE = "map.nc"
PARTIAL = "partial"
#: per-point integrator work stored with every map (``n_<name>`` variables; 0 if not counted)
MAP_COUNTERS = ("steps", "f_evals", "rejected", "layer_crossings")
assert set(MAP_COUNTERS) <= set(COUNTER_NAMES)
RECORD_KEYS = ("metrics", "status", "classification", "t_stop", *(f"n_{c}" for c in MAP_COUNTERS))
#: per-start records of a multi-start map ([k, n_starts] and [k, n_starts, n_metrics])
START_KEYS = ("start_metrics", "start_status", "start_classification", "start_n_steps")


class MapError(ValueError):
    """Bad map input or a folder holding a different map."""


def check_axis(values, name: str, unit: str) -> np.ndarray:
    """A grid axis: finite, non-empty, strictly increasing (clear error otherwise)."""
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 0:
        raise MapError(f"{name}: no points (need at least 1 value in {unit})")
    if not np.all(np.isfinite(a)):
        raise MapError(f"{name}: values must be finite, got {a.tolist()}")
    if a.size > 1 and np.any(np.diff(a) <= 0):
        raise MapError(f"{name}: values must be strictly increasing (empty or inverted range?), "
                       f"got {a[0]:g} .. {a[-1]:g}")
    return a


def manifest_path(model: CompiledModel) -> str:
    return str(model.library_path.parent / "manifest.json")


@dataclass
class MapPlan:
    """Everything that defines a map's values (its fingerprint decides resume)."""

    model: CompiledModel
    velocities: np.ndarray
    forces: np.ndarray
    p_base: np.ndarray
    parameter_toml: str
    sim: SimulationOptions
    met: MetricOptions
    #: extra starts (besides the map's own, ``Start.of(sim)``); () for a single-start map
    starts: tuple[Start, ...] = ()
    tol: AttractorTolerance = AttractorTolerance()

    @property
    def n_points(self) -> int:
        return self.velocities.size * self.forces.size

    @property
    def all_starts(self) -> tuple[Start, ...]:
        """Every start of a point: the map's own (first: its class is ``classification``),
        then the extra ones."""
        return with_primary(Start.of(self.sim), self.starts)

    @property
    def runs_per_point(self) -> int:
        return len(self.all_starts)

    @property
    def record_keys(self) -> tuple[str, ...]:
        return RECORD_KEYS + (START_KEYS if self.starts else ())

    def task_args(self) -> tuple:
        """Extra arguments of :func:`compute_chunk` after (P, sim, met): none for a
        single-start map (the task keeps its single-start signature)."""
        return (self.all_starts,) if self.starts else ()

    def point_params(self, index: np.ndarray) -> np.ndarray:
        """Parameter vectors [k, np] of flat point indices (C order over V, Fz)."""
        iv, jf = np.unravel_index(index, (self.velocities.size, self.forces.size))
        P = np.tile(self.p_base, (index.size, 1))
        P[:, self.model.param_names.index("V")] = self.velocities[iv]
        P[:, self.model.param_names.index("Fz")] = self.forces[jf]
        return P

    def fingerprint(self) -> dict:
        return {"model": self.model.name, "model_hash": self.model.hash,
                "V": self.velocities.tolist(), "Fz": self.forces.tolist(),
                "parameters": dict(zip(self.model.param_names, self.p_base.tolist(), strict=True)),
                "simulation": self.sim.to_attrs(), "metrics": self.met.to_attrs(),
                # not the attractor tolerance: the chunks do not depend on it (grouped on assembly)
                **({"starts": [s.label for s in self.all_starts]} if self.starts else {})}


def compute_chunk(manifest: str, chunk_id: int, P: np.ndarray, sim: SimulationOptions,
                  met: MetricOptions, starts: tuple[Start, ...] | None = None) -> dict[str, np.ndarray]:
    """Simulate and measure the points P [k, np]: metrics [k, m], status/class codes, t_stop,
    and the integrator's counters ``n_steps``, ``n_f_evals``, ... [k] of the run from ``sim``'s
    start. With ``starts`` (the first is ``sim``'s own) every point runs from each of them and
    the records add ``start_metrics`` [k, S, m], ``start_status``, ``start_classification`` and
    ``start_n_steps`` [k, S]; the plain records are those of the first start."""
    from .sweep_backends import worker_model

    model = worker_model(manifest)
    k = P.shape[0]
    out = {"metrics": np.full((k, len(METRIC_NAMES)), math.nan), "status": np.zeros(k, np.int8),
           "classification": np.zeros(k, np.int8), "t_stop": np.zeros(k)}
    out.update({f"n_{c}": np.zeros(k, np.int64) for c in MAP_COUNTERS})
    runs = starts or (Start.of(sim),)
    if starts:
        n = len(starts)
        out.update({"start_metrics": np.full((k, n, len(METRIC_NAMES)), math.nan),
                    "start_status": np.zeros((k, n), np.int8),
                    "start_classification": np.zeros((k, n), np.int8),
                    "start_n_steps": np.zeros((k, n), np.int64)})
    order = longest_first(model, P)
    metric_outputs = [o for o in METRIC_OUTPUTS if o in model.output_names]
    for j, start in enumerate(runs):  # the points of a start together: SIMD lanes (simulate_many)
        # only the outputs the metrics read (and the limited ones) are evaluated at the samples
        done = simulate_many(model, P[order], start.options(sim), outputs=metric_outputs)
        for i, r in zip(order.tolist(), done, strict=True):
            m = r.metrics(met)
            if starts:
                out["start_metrics"][i, j] = m.values()
                out["start_status"][i, j] = STATUSES.index(r.status)
                out["start_classification"][i, j] = CLASSES.index(m.classification)
                out["start_n_steps"][i, j] = r.counters.get("steps", 0)
            if j > 0:
                continue
            out["metrics"][i] = m.values()
            out["status"][i] = STATUSES.index(r.status)
            out["classification"][i] = CLASSES.index(m.classification)
            out["t_stop"][i] = r.t_stop
            for c in MAP_COUNTERS:
                out[f"n_{c}"][i] = r.counters.get(c, 0)
    return out


def longest_first(model: CompiledModel, P: np.ndarray) -> np.ndarray:
    """The order in which a task's points enter the SIMD lanes: decreasing Fz (ties in their
    order). A run's steps grow with Fz (coulomb9's 50 x 50 map: ~15,000 at 10 kN, 25,000-37,000
    at 200 kN), and a task's lanes drain with its last runs: the longest ones first leave short
    ones for the end (the drain's extra lane steps at 128 points a task: 3.1 % in the points'
    order, 0.4 % in this one). Each run's result does not depend on its lane neighbours."""
    if "Fz" not in model.param_names:
        return np.arange(P.shape[0])
    return np.argsort(-P[:, model.param_names.index("Fz")], kind="stable")


FAILED = STATUSES.index("failed")


def _fingerprint_text(fingerprint: dict) -> str:
    return json.dumps(fingerprint, sort_keys=True, default=float)


def _changes(old: dict, new: dict) -> str:
    """What differs between two fingerprints, each entry as ``name old -> new``."""
    changed = [_describe_change(k, old.get(k), new.get(k))
               for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    hint = ("; model_hash changes when the model is rebuilt"
            if old.get("model_hash") != new.get("model_hash") else "")
    return "; ".join(changed) + hint


class PartialStore:
    """Finished chunks of one map in ``DIR/partial`` (atomic writes; safe to interrupt).

    Each chunk file holds its points' records and the settings fingerprint they were computed
    with; :meth:`load` refuses a chunk of other settings (:class:`MapError` naming the file and
    what changed), sets a corrupt one aside as ``<name>.corrupt`` with a message (its points
    are recomputed) and leaves out failed points (retried).
    """

    def __init__(self, folder: Path, fingerprint: dict, keys: tuple[str, ...] = RECORD_KEYS):
        self.keys = keys
        self.folder = folder / PARTIAL
        self.folder.mkdir(parents=True, exist_ok=True)
        self.fingerprint = fingerprint
        self.text = _fingerprint_text(fingerprint)
        spec = self.folder / "spec.json"
        if spec.exists():
            try:
                old = json.loads(spec.read_text())
            except (ValueError, UnicodeDecodeError):
                old = None
            if not isinstance(old, dict):
                _set_aside(spec, "is not a settings fingerprint (corrupt)")
            elif _fingerprint_text(old) != self.text:
                raise MapError(f"{folder} holds a map with different settings (changed: "
                               f"{_changes(old, fingerprint)}); use another --out folder or delete "
                               f"{self.folder}")
        if not spec.exists():
            _atomic_write(spec, self.text.encode())

    def load(self, n_points: int) -> dict[int, dict]:
        """point index -> record of every finished (not failed) point in the chunk files."""
        done: dict[int, dict] = {}
        for f in sorted(self.folder.glob("chunk-*.npz")):
            try:
                with np.load(f) as z:
                    text = str(z["fingerprint"]) if "fingerprint" in z.files else None
                    chunk = {k: z[k] for k in ("index", *self.keys)}
            except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as exc:
                _set_aside(f, f"cannot be read ({type(exc).__name__}: {exc}); its points are recomputed")
                continue
            if text != self.text:
                what = ("carries no settings fingerprint (written by an older nlgshimmy)" if text is None
                        else f"was computed with other settings (changed: "
                             f"{_changes(json.loads(text), self.fingerprint)})")
                raise MapError(f"chunk {f} {what}; use another --out folder or delete {self.folder}")
            index = chunk["index"]
            if index.ndim != 1 or index.size == 0 or index.min() < 0 or index.max() >= n_points or any(
                    chunk[k].shape[0] != index.size for k in self.keys):
                _set_aside(f, "has inconsistent contents; its points are recomputed")
                continue
            for j, idx in enumerate(index):
                if not _point_failed(chunk, j):  # a failed point (any of its starts) is retried
                    done[int(idx)] = {k: chunk[k][j] for k in self.keys}
        return done

    def save(self, index: np.ndarray, result: dict) -> None:
        import io

        buf = io.BytesIO()
        np.savez(buf, index=index, fingerprint=np.array(self.text), **result)
        # a unique name: a retried point never overwrites the chunk of its finished neighbours
        name = f"chunk-{int(index[0]):08d}-{uuid.uuid4().hex[:12]}.npz"
        _atomic_write(self.folder / name, buf.getvalue())


def _point_failed(records: dict, j: int) -> bool:
    """True if point j of ``records`` failed: its run, or (multi-start) any of its starts."""
    if int(records["status"][j]) == FAILED:
        return True
    return "start_status" in records and bool(np.any(records["start_status"][j] == FAILED))


def _set_aside(path: Path, why: str) -> None:
    """Rename a bad partial file to ``<name>.corrupt`` (kept for inspection), saying so."""
    aside = path.with_name(path.name + ".corrupt")
    os.replace(path, aside)
    print(f"nlgshimmy map: warning: {path} {why}; moved to {aside.name}", file=sys.stderr)


def _short(value) -> str:
    if isinstance(value, list) and len(value) > 3:
        return f"{len(value)} values {value[0]:g} .. {value[-1]:g}" if all(
            isinstance(v, int | float) for v in value) else f"{len(value)} values"
    return json.dumps(value, default=float)


def _number(value) -> str:
    return f"{value:g}" if isinstance(value, int | float) else "(none)" if value is None else str(value)


def _describe_change(key: str, old, new) -> str:
    """``key`` (and for settings dicts, which entries) with old -> new values, briefly."""
    if isinstance(old, dict) and isinstance(new, dict):
        subs = [f"{k}: {_number(old.get(k))} -> {_number(new.get(k))}" if key == "parameters" else
                f"{k} {_short(old.get(k))} -> {_short(new.get(k))}"
                for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
        return f"{key} ({', '.join(subs)})"
    return f"{key} {_short(old)} -> {_short(new)}" if key != "model_hash" else key


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def plan_map(model: CompiledModel, velocities, forces, pset=None, overrides: dict | None = None,
             sim: SimulationOptions | None = None, met: MetricOptions | None = None,
             starts=(), tol: AttractorTolerance | None = None) -> MapPlan:
    """Validate the grid and parameters (V, Fz ranges checked against their specs; ``overrides``
    must not set V or Fz, which the grid sets). ``starts``: extra :class:`~.attractors.Start` s
    run at every point besides ``sim``'s own (a multi-start map, see the module docstring);
    ``tol``: when two outcomes are one attractor."""
    V = check_axis(velocities, "V range", "m/s")
    F = check_axis(forces, "Fz range", "N")
    pset = model.complete(pset) if pset is not None else model.default_parameters()
    overrides = dict(overrides or {})
    swept = sorted({"V", "Fz"} & set(overrides))
    if swept:
        raise MapError(f"overrides set {', '.join(swept)}, which the map sweeps: give them as the grid only")
    p_base = model.param_vector(pset, **overrides)
    for v in (V[0], V[-1]):
        for f in (F[0], F[-1]):
            model.param_vector(pset, **{**overrides, "V": v, "Fz": f})  # range errors name V / Fz
    if overrides:
        pset = pset.with_values(**overrides)
    sim = sim or SimulationOptions()
    starts = tuple(s for s in starts if s != Start.of(sim))
    if "delta" not in model.state_names:
        lateral = [s.label for s in (Start.of(sim), *starts) if s.delta0 != 0]
        if lateral:
            raise MapError(f"starts {', '.join(lateral)}: model {model.name} has no lateral state delta "
                           f"(give psi0 starts only)")
    return MapPlan(model, V, F, p_base, pset.to_toml(), sim, met or MetricOptions(), starts,
                   tol or AttractorTolerance())


def run_map(plan: MapPlan, out_dir: str | Path | None = None, workers: int = 1,
            scheduler: str | None = None, dask_local: bool = False, chunk_size: int | None = None,
            progress: bool = True, timeout: float = 10.0, desc: str | None = None,
            on_points=None) -> ShimmyMap:
    """Compute (or resume) the map of ``plan``; with ``out_dir`` persist and write ``map.nc``.

    Points whose run failed (status ``failed``: no equilibrium, the integrator stopped inside the
    limits) or whose chunk raised or lost its worker are in the map with status ``failed``;
    ``ShimmyMap.failures`` lists the chunk errors, and a rerun retries those points. With
    ``out_dir`` the folder is locked for the run (:class:`.folder_lock.FolderBusy` if another
    run holds it). ``desc`` names the progress bar (default "<model> map"); ``on_points(n)`` is
    called with the number of points each finished chunk adds (e.g. an overall progress bar)."""
    from .folder_lock import FolderLock

    if chunk_size is not None and chunk_size < 1:
        raise MapError(f"chunk_size = {chunk_size} points per task is outside its valid range: "
                       f"an integer >= 1 (or None: automatic)")
    if out_dir is None:
        return _compute(plan, None, workers, scheduler, dask_local, chunk_size, progress, timeout, desc,
                        on_points)
    out_dir = Path(out_dir)
    with FolderLock(out_dir):
        store = PartialStore(out_dir, plan.fingerprint(), plan.record_keys)
        shimmy = _compute(plan, store, workers, scheduler, dask_local, chunk_size, progress, timeout, desc,
                          on_points)
        shimmy.save(out_dir / MAP_FILE)
    return shimmy


def _compute(plan: MapPlan, store: PartialStore | None, workers: int, scheduler: str | None,
             dask_local: bool, chunk_size: int | None, progress: bool, timeout: float,
             desc: str | None = None, on_points=None) -> ShimmyMap:
    from tqdm import tqdm

    done = store.load(plan.n_points) if store else {}
    missing = np.array([i for i in range(plan.n_points) if i not in done], dtype=np.int64)
    failures: list[str] = []
    warm = threading.Thread(target=_warm_up_xarray, name="xarray warm-up", daemon=True)
    n_par = max(workers, 1)

    def warm_up_if_idle(pending: int) -> None:
        """start the warm-up once a worker idles (fewer tasks left than workers), or at once with
        one worker (it runs in this process: the warm-up takes another core)"""
        if warm.ident is None and (n_par == 1 or pending < n_par):
            warm.start()

    if missing.size:
        cs = chunk_size or auto_chunk_size(missing.size, n_par, batch_lanes(plan.model))
        pieces = [missing[i:i + cs] for i in range(0, missing.size, cs)]
        pending = len(pieces)
        warm_up_if_idle(pending)
        backend = make_backend(workers, scheduler, dask_local, timeout)
        extra = plan.task_args()
        tasks = ((cid, plan.point_params(idx), plan.sim, plan.met, *extra) for cid, idx in enumerate(pieces))
        bar = tqdm(total=plan.n_points, initial=plan.n_points - missing.size, unit="pt",
                   desc=desc or f"{plan.model.name} map", disable=not progress, smoothing=0.1)
        try:
            for cid, outcome in backend.run(_task(), manifest_path(plan.model), tasks):
                pending -= 1
                warm_up_if_idle(pending)
                if isinstance(outcome, ChunkFailure):  # not saved: its points are retried on resume
                    failures.append(f"{_points_text(plan, pieces[cid])}: {outcome.message}")
                    outcome = _failed_records(len(pieces[cid]), plan)
                elif store:
                    store.save(pieces[cid], outcome)
                for j, idx in enumerate(pieces[cid]):
                    done[int(idx)] = {k: outcome[k][j] for k in plan.record_keys}
                bar.update(len(pieces[cid]))
                if on_points is not None:
                    on_points(len(pieces[cid]))
        finally:
            bar.close()
            backend.close()
    warm_up_if_idle(0)
    warm.join()
    shimmy = ShimmyMap(_assemble(plan, done))
    shimmy.n_computed = int(missing.size)
    shimmy.failures = failures
    return shimmy


def _warm_up_xarray() -> None:
    """Imports xarray and the pandas indexes behind a Dataset's coordinates: ~0.7 s (of a
    50 x 50 map's ~12 s on 2 workers) that would otherwise follow the last point. :func:`_compute`
    runs it once the task queue is empty and a worker idles (the map's other tasks still run)."""
    import xarray as xr

    xr.Dataset({"a": ("x", np.zeros(1))}, coords={"x": ("x", np.zeros(1))})


#: most points per task: what a resume can lose, and ~150 MB of one start's samples at the
#: defaults. Each task ends with its SIMD lanes draining (its last runs in fewer lanes, at a full
#: lane step's cost): at 64 points a task that cost 12 % of the 50 x 50 map's time (14.3-15.8 s
#: against 12.9-13.2 s at 128, interleaved runs)
MAX_CHUNK = 128


def auto_chunk_size(n_points: int, workers: int, lanes: int) -> int:
    """Points per task: about 8 tasks per worker (progress, balance), but at least 4 lane
    fills (the SIMD lanes of :func:`.simulate.simulate_many` stay busy) while every worker gets
    a task, and at most MAX_CHUNK."""
    cs = math.ceil(n_points / (8 * workers))
    floor = min(4 * lanes, math.ceil(n_points / workers))
    return int(max(1, min(MAX_CHUNK, max(cs, floor))))


def _failed_records(k: int, plan: MapPlan) -> dict[str, np.ndarray]:
    """Records of k points whose chunk did not return: status and class ``failed``, NaN metrics."""
    out = {"metrics": np.full((k, len(METRIC_NAMES)), math.nan), "status": np.full(k, FAILED, np.int8),
           "classification": np.full(k, CLASSES.index("failed"), np.int8), "t_stop": np.zeros(k),
           **{f"n_{c}": np.zeros(k, np.int64) for c in MAP_COUNTERS}}
    if plan.starts:
        n = plan.runs_per_point
        out.update({"start_metrics": np.full((k, n, len(METRIC_NAMES)), math.nan),
                    "start_status": np.full((k, n), FAILED, np.int8),
                    "start_classification": np.full((k, n), CLASSES.index("failed"), np.int8),
                    "start_n_steps": np.zeros((k, n), np.int64)})
    return out


def _points_text(plan: MapPlan, index: np.ndarray, show: int = 3) -> str:
    """'2 points (V, Fz) = (10, 20000), (10, 110000)' [m/s, N] for flat point indices."""
    iv, jf = np.unravel_index(index, (plan.velocities.size, plan.forces.size))
    pairs = [f"({plan.velocities[i]:g}, {plan.forces[j]:g})"
             for i, j in zip(iv[:show], jf[:show], strict=True)]
    more = ", ..." if index.size > show else ""
    return f"{index.size} point{'s' if index.size > 1 else ''} (V, Fz) = {', '.join(pairs)}{more}"


def _task():
    """The chunk function (looked up at call time so tests can count calls)."""
    return compute_chunk


#: class -> what it means, for the ``classification`` variable's comment (metrics.py)
_CLASS_TEXT = ("stable: psi and delta amplitudes below metric_stable_amplitude and not growing; "
               "growing: envelope still growing faster than metric_growth_tol at t_end (any amplitude; "
               "not settled, no shimmy class); decaying: larger but clearly decaying at t_end (no "
               "shimmy); onset: larger amplitude below metric_shimmy_amplitude, neither growing nor "
               "decaying (no shimmy class); rotational-dominant: psi_amp >= metric_dominance_ratio * "
               "delta_amp (both in rad); lateral-dominant: otherwise; diverged: run left the state "
               "limits; failed: no equilibrium or integrator failure")


def _assemble(plan: MapPlan, done: dict[int, dict]):
    import xarray as xr

    shape = (plan.velocities.size, plan.forces.size)
    order = range(plan.n_points)
    metrics = np.array([done[i]["metrics"] for i in order]).reshape(*shape, len(METRIC_NAMES))
    window = f" (the last {plan.sim.window:g} s of {plan.sim.t_end:g} s)"
    data = {}
    for k, name in enumerate(METRIC_NAMES):
        long_name, definition = METRIC_DESCRIPTIONS[name]
        data[name] = (("V", "Fz"), metrics[..., k], {"long_name": long_name, "units": METRIC_UNITS[name],
                                                     "comment": definition + window + "; NaN where the "
                                                     "run did not end ok"})
    meanings = {"status": ("run status", "how the run ended: ok; diverged (non-finite or beyond "
                           "sim_limits_divergence_factor x a state limit); failed (no static equilibrium "
                           "or integrator failure inside the limits); state-limit (beyond a state or "
                           "output limit)"),
                "classification": ("shimmy class", _CLASS_TEXT)}
    for name, labels in (("status", STATUSES), ("classification", CLASSES)):
        codes = np.array([done[i][name] for i in order], dtype=np.int8).reshape(shape)
        long_name, comment = meanings[name]
        data[name] = (("V", "Fz"), codes, {"long_name": long_name, "comment": comment,
                                           "flag_values": np.arange(len(labels), dtype=np.int8),
                                           "flag_meanings": " ".join(labels)})
    data["t_stop"] = (("V", "Fz"), np.array([done[i]["t_stop"] for i in order]).reshape(shape),
                      {"long_name": "simulated time reached", "units": "s",
                       "comment": "sim_t_end for a run that ended ok, else the end of the last "
                                  "integrated segment"})
    for c in MAP_COUNTERS:
        key = f"n_{c}"
        counts = np.array([done[i].get(key, 0) for i in order], dtype=np.int64).reshape(shape)
        data[key] = (("V", "Fz"), counts, {
            "long_name": f"integrator {c.replace('_', ' ')} per run", "units": "1",
            "comment": f"{c.replace('_', ' ')} of the run of this point as its integrator counted them "
                       f"(deterministic, unlike times; 0 where the integrator does not count them)"})
    pset = dict(zip(plan.model.param_names, plan.p_base.tolist(), strict=True))
    pset.pop("V"), pset.pop("Fz")  # the coordinates
    attrs = common_attrs(plan.model.name, plan.model.hash, plan.model.family, pset, asdict(plan.sim),
                         f"nlgshimmy shimmy map of model {plan.model.name} over (V, Fz)")
    attrs["parameter_set"] = plan.parameter_toml
    attrs.update(flat_attrs("metric", plan.met.to_attrs()))
    coords = {"V": ("V", plan.velocities, {"long_name": "forward velocity", "units": "m/s"}),
              "Fz": ("Fz", plan.forces, {"long_name": "vertical force from the airframe", "units": "N"})}
    if plan.starts:
        coords.update(_start_data(plan, done, data, window))
        attrs.update(flat_attrs("attractor", plan.tol.to_attrs()))
        attrs["starts"] = "; ".join(s.label for s in plan.all_starts)
    return xr.Dataset(data, coords=coords, attrs=attrs)


#: per-start metrics stored in a multi-start map (``start_<name>``)
START_METRICS = ("psi_amp", "delta_amp", "frequency", "growth_rate", "eta_rate")
#: attractor index of a start that reached none (not settled, or failed)
NO_ATTRACTOR = -1


def _start_data(plan: MapPlan, done: dict[int, dict], data: dict, window: str) -> dict:
    """Adds the per-start and per-attractor variables of a multi-start map to ``data``;
    returns the ``start`` coordinates."""
    shape = (plan.velocities.size, plan.forces.size)
    starts = plan.all_starts
    n_s = len(starts)
    order = range(plan.n_points)
    sm = np.array([done[i]["start_metrics"] for i in order])  # [n, S, m]
    codes = np.array([done[i]["start_classification"] for i in order], dtype=np.int8)  # [n, S]
    col = {name: sm[..., METRIC_NAMES.index(name)] for name in METRIC_NAMES}
    labels = np.array(CLASSES, dtype=object)[codes]
    of, per_point = attractor_arrays(labels, col["psi_amp"], col["delta_amp"], col["frequency"],
                                     col["growth_rate"], plan.tol, plan.met.stable_amplitude)
    dims_s = ("V", "Fz", "start")
    for name in START_METRICS:
        long_name, definition = METRIC_DESCRIPTIONS[name]
        data[f"start_{name}"] = (dims_s, col[name].reshape(*shape, n_s), {
            "long_name": f"{long_name}, per start", "units": METRIC_UNITS[name],
            "comment": definition + window + " of the run from each start; NaN where it did not end ok"})
    for name, labels_, rec in (("status", STATUSES, "start_status"), ("classification", CLASSES,
                                                                      "start_classification")):
        values = np.array([done[i][rec] for i in order], dtype=np.int8).reshape(*shape, n_s)
        data[f"start_{name}"] = (dims_s, values, {
            "long_name": f"run {name}, per start", "comment": f"the {name} of the run from each start",
            "flag_values": np.arange(len(labels_), dtype=np.int8), "flag_meanings": " ".join(labels_)})
    data["start_n_steps"] = (dims_s, np.array([done[i]["start_n_steps"] for i in order],
                                              dtype=np.int64).reshape(*shape, n_s),
                             {"long_name": "integrator steps per run, per start", "units": "1"})
    data["start_attractor"] = (dims_s, of.reshape(*shape, n_s), {
        "long_name": "attractor reached by each start", "units": "1",
        "comment": f"index on the attractor dimension of the distinct attractor the start reached; "
                   f"{NO_ATTRACTOR}: none (the response had not settled: growing, onset, decaying, a shimmy "
                   f"class with |growth rate| > attractor_settled_rate; or the run failed). Identity: same "
                   f"class and, for shimmy cycles, psi_amp and delta_amp within attractor_amplitude_rtol x "
                   f"the larger amplitude + metric_stable_amplitude, frequency within "
                   f"attractor_frequency_rtol (analysis/nonlinear/attractors.py)"})
    n_att = np.array([len(a) for a in per_point], dtype=np.int8)
    n_a = max(1, int(n_att.max()) if n_att.size else 1)
    a_cls = np.full((plan.n_points, n_a), NO_ATTRACTOR, np.int8)
    a_val = {k: np.full((plan.n_points, n_a), math.nan) for k in ("psi_amp", "delta_amp", "frequency")}
    a_n = np.zeros((plan.n_points, n_a), np.int8)
    for i, atts in enumerate(per_point):
        for k, a in enumerate(atts):
            a_cls[i, k] = CLASSES.index(a.classification)
            a_n[i, k] = len(a.starts)
            for key in a_val:
                a_val[key][i, k] = getattr(a, key)
    dims_a = ("V", "Fz", "attractor")
    data["n_attractors"] = (("V", "Fz"), n_att.reshape(shape), {
        "long_name": "number of distinct attractors reached", "units": "1",
        "comment": f"distinct settled responses reached from the {n_s} starts (start dimension); more than "
                   f"one: multistable (bistable with two)"})
    data["attractor_classification"] = (dims_a, a_cls.reshape(*shape, n_a), {
        "long_name": "class of each distinct attractor",
        "comment": f"{NO_ATTRACTOR}: no attractor in this slot",
        "flag_values": np.arange(-1, len(CLASSES), dtype=np.int8),
        "flag_meanings": " ".join(("none", *CLASSES))})
    for key, unit in (("psi_amp", "rad"), ("delta_amp", "rad"), ("frequency", "Hz")):
        data[f"attractor_{key}"] = (dims_a, a_val[key].reshape(*shape, n_a), {
            "long_name": f"{METRIC_DESCRIPTIONS[key][0]} of each distinct attractor", "units": unit,
            "comment": "that of the first start reaching it; NaN: no attractor in this slot"})
    data["attractor_n_starts"] = (dims_a, a_n.reshape(*shape, n_a), {
        "long_name": "number of starts reaching each attractor", "units": "1"})
    return {"start": ("start", np.arange(n_s), {"long_name": "start index (0: the map's own start)"}),
            "start_psi0": ("start", np.array([s.psi0 for s in starts]), {
                "long_name": "initial torsion psi(0)", "units": "rad"}),
            "start_delta0": ("start", np.array([s.delta0 for s in starts]), {
                "long_name": "initial lateral angle added to delta(0)", "units": "rad"}),
            "attractor": ("attractor", np.arange(n_a), {"long_name": "attractor index"})}


class ShimmyMap:
    """A computed map: ``.dataset`` (xarray, dims V, Fz), save/load and figure helpers."""

    def __init__(self, dataset):
        self.dataset = dataset
        self.n_computed: int | None = None  # points computed by the run that made it (rest resumed)
        self.failures: list[str] = []  # chunk errors of that run (points retried on resume)

    @property
    def n_failed(self) -> int:
        """Points with status ``failed``, from any of their starts (retried when the map is run
        again)."""
        failed = self.dataset["status"].values == FAILED
        if "start_status" in self.dataset:
            failed |= np.any(self.dataset["start_status"].values == FAILED, axis=-1)
        return int(np.count_nonzero(failed))

    @property
    def multi_start(self) -> bool:
        """True for a map run from several starts per point (it has the attractor variables)."""
        return "n_attractors" in self.dataset

    def multistable(self) -> np.ndarray:
        """True [nV, nFz] where more than one distinct attractor was reached (all False for a
        single-start map)."""
        if not self.multi_start:
            return np.zeros((self.dataset.sizes["V"], self.dataset.sizes["Fz"]), dtype=bool)
        return self.dataset["n_attractors"].values > 1

    def attractor_labels(self) -> np.ndarray:
        """Per point [nV, nFz], the classes of its distinct attractors joined by ' + ' (in
        CLASSES order), '' where no start settled; a single-start map: its class per point."""
        if not self.multi_start:
            return self.labels()
        codes = self.dataset["attractor_classification"].values
        out = np.empty(codes.shape[:2], dtype=object)
        for idx in np.ndindex(out.shape):
            present = sorted({int(c) for c in codes[idx] if c >= 0})
            out[idx] = " + ".join(CLASSES[c] for c in present)
        return out

    def start_results(self, V: float, Fz: float) -> list[dict]:
        """The outcome of every start at the grid point nearest (V [m/s], Fz [N]): dicts with
        start (label), psi0, delta0 [rad], classification, psi_amp, delta_amp [rad], frequency
        [Hz], attractor (index, -1 none). [] for a single-start map."""
        if not self.multi_start:
            return []
        ds = self.dataset
        i = int(np.argmin(np.abs(ds["V"].values - V)))
        j = int(np.argmin(np.abs(ds["Fz"].values - Fz)))
        out = []
        for k in range(ds.sizes["start"]):
            start = Start(float(ds["start_psi0"].values[k]), float(ds["start_delta0"].values[k]))
            out.append({"start": start.label, "psi0": start.psi0, "delta0": start.delta0,
                        "classification": CLASSES[int(ds["start_classification"].values[i, j, k])],
                        **{n: float(ds[f"start_{n}"].values[i, j, k]) for n in ("psi_amp", "delta_amp",
                                                                                "frequency")},
                        "attractor": int(ds["start_attractor"].values[i, j, k])})
        return out

    @classmethod
    def load(cls, path: str | Path) -> ShimmyMap:
        from .file_attrs import read_dataset

        return cls(read_dataset(path))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        from .file_attrs import encoding

        self.dataset.to_netcdf(tmp, engine="h5netcdf", encoding=encoding(self.dataset))
        os.replace(tmp, path)
        return path

    @property
    def model(self) -> str:
        return self.dataset.attrs["model"]

    def labels(self) -> np.ndarray:
        """Class label per point [nV, nFz] (strings)."""
        return np.array(CLASSES, dtype=object)[self.dataset["classification"].values]

    def counts(self) -> dict[str, int]:
        lab = self.labels().ravel().tolist()
        return {c: lab.count(c) for c in CLASSES if c in lab}

    def pick_points(self, growth_tol: float | None = None,
                    interior: bool = True) -> dict[str, tuple[float, float] | None]:
        """Points A, B, C of this map alone (see :func:`pick_points`; for a figure of several
        maps use :func:`common_points`)."""
        return pick_points([self], growth_tol=growth_tol, interior=interior)

    def plot_amplitudes(self, path: str | Path | None = None, title: str = ""):
        """Amplitude figure: Fig 11 surfaces and top views for a 2-D map (``title``: its
        heading, default "shimmy amplitudes, <model> ..."); for a map with one V or one Fz
        value, psi and delta amplitude [rad] against the swept variable
        (:func:`plot_amplitude_lines`); None (nothing drawn) for a single point."""
        sizes = self.dataset.sizes
        if sizes["V"] > 1 and sizes["Fz"] > 1:
            from ..figures.nonlinear_figures import plot_amplitude_surfaces

            return plot_amplitude_surfaces(self, path, title=title)
        if sizes["V"] == 1 and sizes["Fz"] == 1:
            return None
        return plot_amplitude_lines(self, path)


def plot_amplitude_lines(shimmy_map: ShimmyMap, path: str | Path | None = None):
    """psi and delta amplitude [rad] against the swept variable of a one-row map (one V or one
    Fz value); failed / diverged points are gaps. Returns the matplotlib figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    ds = shimmy_map.dataset
    swept, fixed = ("V", "Fz") if ds.sizes["Fz"] == 1 else ("Fz", "V")
    scale, label = {"V": (1.0, "V [m/s]"), "Fz": (1e-3, "Fz [kN]")}[swept]
    fixed_value = float(ds[fixed].values[0])
    fixed_text = f"V = {fixed_value:.4g} m/s" if fixed == "V" else f"Fz = {fixed_value / 1e3:.4g} kN"
    x = ds[swept].values * scale
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (var, what) in zip(axes, (("psi_amp", "rotational amplitude psi [rad]"),
                                      ("delta_amp", "lateral amplitude delta [rad]")), strict=True):
        ax.plot(x, ds[var].values.ravel(), marker=".")
        ax.set(xlabel=label, ylabel=what)
        ax.grid(alpha=0.3)
    fig.suptitle(f"shimmy amplitudes, {shimmy_map.model}, {fixed_text}")
    if path is not None:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


POINT_CLASSES = (("A", "stable"), ("B", "rotational-dominant"), ("C", "lateral-dominant"))
#: classes making up the region a point class is picked inside (default: the class alone): the
#: stable region is the no-shimmy one, ``stable`` and ``decaying`` (as in the region plots)
POINT_REGIONS = {"stable": NO_SHIMMY}


def _growth_tol(shimmy_maps: list[ShimmyMap]) -> float:
    """The largest ``growth_tol`` [1/s] of the maps' metric options (default MetricOptions')."""
    tols = [options_from_attrs(m.dataset.attrs, "metric").get("growth_tol") for m in shimmy_maps]
    tols = [t for t in tols if t is not None]
    return max(tols) if tols else MetricOptions().growth_tol


def settled_mask(shimmy_map: ShimmyMap, cls: str, growth_tol: float) -> np.ndarray:
    """True [nV, nFz] where the response of class ``cls`` has settled by t_end.

    Shimmy classes (limit cycles): |growth_rate| < growth_tol [1/s]. ``stable``: not growing
    (growth_rate <= growth_tol, or NaN: decayed below the integrator's noise floor); a decaying
    response below the stable amplitude stays stable.
    """
    g = shimmy_map.dataset["growth_rate"].values
    with np.errstate(invalid="ignore"):
        if cls == "stable":
            return np.isnan(g) | (g <= growth_tol)
        return np.abs(g) < growth_tol


def pick_points(shimmy_maps: list[ShimmyMap], growth_tol: float | None = None,
                interior: bool = True) -> dict[str, tuple[float, float] | None]:
    """Points A (stable), B (rotational-dominant), C (lateral-dominant) common to maps on one grid.

    For each class, the candidates are the grid points where every map has that class and has
    settled (:func:`settled_mask`; ``growth_tol`` [1/s], default the maps' metric option) and,
    with ``interior``, which are not on the grid's edges or corners (axes with fewer than 3
    values have no interior and are exempt). The point picked is the candidate deepest inside
    the common region (largest grid distance to a point outside it or beyond the grid edge);
    ties go to the candidate nearest the region's centroid. None if there is no candidate.
    The region of A is the no-shimmy one (:data:`POINT_REGIONS`: ``stable`` or ``decaying`` in
    every map, as in the region plots), so decaying points do not make a boundary; A itself is
    a ``stable`` point (a decaying one has not settled).
    Returns name -> (V [m/s], Fz [N]).
    """
    from scipy.ndimage import distance_transform_edt

    if not shimmy_maps:
        raise MapError("pick_points: no maps given")
    ds0 = shimmy_maps[0].dataset
    V, F = ds0["V"].values, ds0["Fz"].values
    for other in shimmy_maps[1:]:
        o = other.dataset
        if not (np.array_equal(o["V"].values, V) and np.array_equal(o["Fz"].values, F)):
            raise MapError("pick_points: the maps must share one (V, Fz) grid")
    tol = _growth_tol(shimmy_maps) if growth_tol is None else growth_tol
    allowed = np.ones((V.size, F.size), dtype=bool)
    if interior:
        if V.size >= 3:
            allowed[[0, -1], :] = False
        if F.size >= 3:
            allowed[:, [0, -1]] = False
    out: dict[str, tuple[float, float] | None] = {}
    for key, cls in POINT_CLASSES:
        region = POINT_REGIONS.get(cls, (cls,))
        inside = np.logical_and.reduce([np.isin(m.labels(), region) for m in shimmy_maps])
        ok = (inside & allowed
              & np.logical_and.reduce([(m.labels() == cls) & settled_mask(m, cls, tol) for m in shimmy_maps]))
        if not ok.any():
            out[key] = None
            continue
        dist = distance_transform_edt(np.pad(inside, 1, constant_values=False))[1:-1, 1:-1]
        best = np.argwhere(ok & (dist == dist[ok].max()))
        centre = np.argwhere(inside).mean(axis=0)
        i, j = best[np.argmin(np.sum((best - centre) ** 2, axis=1))]
        out[key] = (float(V[i]), float(F[j]))
    return out


def common_points(shimmy_maps: list[ShimmyMap] | dict[str, ShimmyMap], points: dict | None = None,
                  growth_tol: float | None = None,
                  interior: bool = True) -> dict[str, tuple[float, float] | None]:
    """The one point set (A, B, C) of a figure: ``points`` (name -> (V [m/s], Fz [N]), e.g. the
    user's ``--points``) if given, else :func:`pick_points` over every map the figure draws
    (``shimmy_maps``: a list, or a dict label -> ShimmyMap), so the markers on the region plot
    and the time histories below it are the same points, valid in all of its maps."""
    if points:
        return dict(points)
    maps = list(shimmy_maps.values()) if isinstance(shimmy_maps, dict) else list(shimmy_maps)
    return pick_points(maps, growth_tol=growth_tol, interior=interior)
