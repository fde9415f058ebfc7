"""The stability atlas of a (V, Fz) window: exact curves and the regions they bound.

Contents, all computed on the compiled model (SI units):

* **Hopf curves** of every mode crossing the window (:func:`.hopf_curve.hopf_curve`,
  started from the linear boundary's crossings at a few V), with l1 (soft / hard onset),
  the critical mode, and the generalized-Hopf and double-Hopf points;
* **cycle slices**: on ``n_slices`` values of Fz, a cycle branch in V from every Hopf
  point of the slice (until it reaches another Hopf point or the window's edge), with
  Floquet stability, folds of cycles (LPC), period doubling (PD) and torus (NS) points;
* **fold-of-cycles curves** continued in (V, Fz) from every LPC found on a slice
  (:mod:`.cycle_folds`): the edges of the bistable regions;
* **regions** on a grid of ``n_v`` velocities x the slices: the equilibrium's linear
  stability and the stable cycles present give ``REGIONS`` (``bistable``: a stable cycle
  coexists with the stable straight rolling);
* optionally the time-integration :class:`ShimmyMap` of the same window, drawn beneath
  (its staircase beside the exact curves), and reference boundary curves (e.g. linear5).

Torus (NS) points are located on each slice and joined across slices, not continued in
two parameters.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cycle_result import CycleBranch
from .cycles import CycleError, CycleSettings, cycle_branch

#: m/s: slices look for Hopf points down to this velocity, below the window
V_SEARCH_MIN = 0.5
#: region labels of the atlas grid (index = stored code)
REGIONS = ("stable", "bistable", "torsional shimmy", "lateral shimmy", "two stable cycles",
           "no stable state found", "not computed")


def _slice_task(manifest: str, p: np.ndarray, fz: float, v_range: tuple[float, float],
                settings: CycleSettings) -> tuple[float, list[CycleBranch], list[str]]:
    """All cycle branches of one Fz slice (a process-pool task: the model reloads by path)."""
    from ..compiled import CompiledModel

    model = CompiledModel.from_manifest(manifest)
    return _slice(model, p, fz, v_range, settings)


def _slice(model, p: np.ndarray, fz: float, v_range: tuple[float, float],
           settings: CycleSettings) -> tuple[float, list[CycleBranch], list[str]]:
    from ..linear.boundary import stability_boundary

    q = p.copy()
    q[model.param_names.index("Fz")] = fz
    # Hopf points below the window start branches that enter it (a mode unstable at V_min)
    lo = min(V_SEARCH_MIN, v_range[0])
    res = stability_boundary(model, [fz], along="Fz", locate="V", p=q, locate_range=(lo, v_range[1]))
    hopfs = sorted((c for c in res.crossings if c.frequency_hz > 0), key=lambda c: c.value)
    branches, notes, done = [], [], []
    for c in hopfs:
        if any(abs(c.value - v) <= 1e-3 * max(abs(v), 1.0) for v in done):
            continue  # the end of a branch already computed
        q[model.param_names.index("V")] = c.value
        try:
            br = cycle_branch(model, q, "V", start="hopf", lower=lo, upper=v_range[1],
                              settings=settings, hopf_omega=abs(c.eigenvalue.imag))
        except CycleError as exc:
            notes.append(f"Fz = {fz:g}: no branch from the Hopf point at V = {c.value:g}: {exc}")
            continue
        branches.append(br)
        done += [s.parameter for s in br.special if s.kind == "hopf"]
        if br.failed:
            notes.append(f"Fz = {fz:g}: branch from V = {c.value:g} ended '{br.status}' at "
                         f"V = {br.parameter[-1]:g} ({br.message})")
    return fz, branches, notes


def _mode_of(branch: CycleBranch) -> str:
    for mode in ("torsional", "lateral"):
        if mode in branch.start:
            return mode
    return "cycle"


def stable_intervals(branch: CycleBranch) -> list[tuple[float, float]]:
    """V intervals [a, b] covered by stable cycles of the branch (between branch points)."""
    out = []
    st = branch.stable
    for i in range(len(branch) - 1):
        if st[i] and st[i + 1]:
            a, b = sorted((branch.parameter[i], branch.parameter[i + 1]))
            out.append((a, b))
    return out


@dataclass
class StabilityAtlas:
    """Curves, special points and regions of one (V, Fz) window (see module docstring)."""

    model: str
    model_hash: str
    params: dict[str, float]
    v: np.ndarray  # [n_v] m/s
    fz: np.ndarray  # [n_slices] N
    regions: np.ndarray  # [n_v, n_slices] codes into REGIONS
    hopf_curves: list[dict]  # V, Fz, l1, criticality, mode arrays per curve
    fold_curves: list[dict]  # V, Fz arrays per curve, status
    special: list[dict]  # kind, V, Fz (GH, double Hopf, LPC, NS, PD points)
    notes: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    branches: list[CycleBranch] = field(default_factory=list, repr=False)
    shimmy_map: object = None
    references: dict = field(default_factory=dict)  # label -> (V, Fz) curves

    def labels(self) -> np.ndarray:
        return np.array(REGIONS, dtype=object)[self.regions]

    def counts(self) -> dict[str, int]:
        lab = self.labels().ravel().tolist()
        return {r: lab.count(r) for r in REGIONS if r in lab}

    def summary(self) -> str:
        lines = [f"{self.model}: atlas of V in [{self.v[0]:g}, {self.v[-1]:g}] m/s x Fz in "
                 f"[{self.fz[0]:g}, {self.fz[-1]:g}] N ({len(self.fz)} slices)"]
        for c in self.hopf_curves:
            crit = sorted(set(c["criticality"]))
            lines.append(f"  Hopf curve ({c['mode']}): {len(c['V'])} points, {', '.join(crit)}")
        lines.append(f"  fold-of-cycles curves: {len(self.fold_curves)}")
        kinds: dict[str, int] = {}
        for s in self.special:
            kinds[s["kind"]] = kinds.get(s["kind"], 0) + 1
        if kinds:
            lines.append("  special points: " + ", ".join(f"{k} x{n}" for k, n in kinds.items()))
        lines.append("  regions (grid points): " + ", ".join(f"{k} {n}" for k, n in
                                                          self.counts().items()))
        lines.append("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.timings.items()))
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    # --- files ---------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """NetCDF: the region grid, with curves, points, parameters and hash as attributes."""
        import xarray as xr

        path = Path(path)
        ds = xr.Dataset(
            {"region": (("V", "Fz"), self.regions.astype(np.int64),
                        {"labels": json.dumps(REGIONS)})},
            coords={"V": ("V", self.v, {"units": "m/s"}), "Fz": ("Fz", self.fz, {"units": "N"})},
            attrs={"model": self.model, "model_hash": self.model_hash,
                   "hopf_curves": json.dumps(_jsonable(self.hopf_curves)),
                   "fold_curves": json.dumps(_jsonable(self.fold_curves)),
                   "special": json.dumps(_jsonable(self.special)),
                   "notes": json.dumps(self.notes), "timings": json.dumps(self.timings),
                   "references": json.dumps(_jsonable(self.references)),
                   **{f"p_{k}": float(v) for k, v in self.params.items()}})
        ds.to_netcdf(path, engine="h5netcdf")
        return path

    @classmethod
    def load(cls, path: str | Path) -> StabilityAtlas:
        from ..nonlinear.file_attrs import read_dataset

        ds = read_dataset(path)
        a = ds.attrs

        def arrays(items):
            return [{k: (np.asarray(v) if isinstance(v, list) and k not in ("criticality",)
                         else v) for k, v in d.items()} for d in items]

        refs = {k: tuple(np.asarray(x) for x in v) for k, v in json.loads(a["references"]).items()}
        return cls(a["model"], a["model_hash"],
                   {k[2:]: float(v) for k, v in a.items() if k.startswith("p_")},
                   ds["V"].values, ds["Fz"].values, ds["region"].values,
                   arrays(json.loads(a["hopf_curves"])), arrays(json.loads(a["fold_curves"])),
                   json.loads(a["special"]), json.loads(a["notes"]), json.loads(a["timings"]),
                   references=refs)

    def plot(self, path: str | Path | None = None, title: str = ""):
        from ..figures.bifurcation_figures import plot_atlas

        return plot_atlas(self, path, title=title)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _hopf_curves(model, p: np.ndarray, v_range, fz_range, notes: list[str]) -> list:
    """Every Hopf curve through the window: started at crossings found at a few V."""
    from ..linear.boundary import stability_boundary
    from .hopf import hopf_points_from_boundary
    from .hopf_curve import hopf_curve

    curves = []
    for V in np.linspace(v_range[0], v_range[1], 4):
        b = stability_boundary(model, [V], along="V", locate="Fz", p=p, locate_range=fz_range)
        pts, more = hopf_points_from_boundary(model, b, p)
        notes += more
        for h in pts:
            if any(_on_curve(c, h.value("V"), h.value("Fz"), v_range, fz_range) for c in curves):
                continue
            c = hopf_curve(model, h, along="V", locate="Fz", along_range=v_range,
                           locate_range=fz_range)
            if c.failed:
                notes.append(f"Hopf curve from V = {h.value('V'):g}, Fz = {h.value('Fz'):g} "
                             f"ended {c.status}: {c.messages}")
            curves.append(c)
    return curves


def _on_curve(curve, v: float, fz: float, v_range, fz_range) -> bool:
    """True if (v, fz) lies within 1e-3 of the window size of the curve's polyline."""
    P = np.column_stack([curve.along_values / np.ptp(v_range), curve.locate_values / np.ptp(fz_range)])
    x = np.array([v / np.ptp(v_range), fz / np.ptp(fz_range)])
    if len(P) == 1:
        return bool(np.linalg.norm(P[0] - x) < 1e-3)
    a, b = P[:-1], P[1:]
    d = b - a
    t = np.clip(np.einsum("ij,ij->i", x - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
    return bool(np.min(np.linalg.norm(a + t[:, None] * d - x, axis=1)) < 1e-3)


def classify(model, p: np.ndarray, v: np.ndarray, fz: np.ndarray,
             slices: dict[float, list[CycleBranch]]) -> np.ndarray:
    """Region codes [n_v, n_fz] from the linear stability and the stable cycle intervals."""
    from ..linear.boundary import make_slices

    st = make_slices(model, "V", v, "Fz", p, fz).grid_spectra()  # [n_v, n_fz, n]
    eq_stable = np.all(st.real < 0, axis=2)
    out = np.full((len(v), len(fz)), REGIONS.index("not computed"))
    for j, f in enumerate(fz):
        stable_modes = [set() for _ in v]  # modes, not branches: a branch found twice counts once
        for br in slices.get(float(f), []):
            for a, b in stable_intervals(br):
                for i in np.flatnonzero((v >= a) & (v <= b)):
                    stable_modes[i].add(_mode_of(br))
        for i in range(len(v)):
            modes = sorted(stable_modes[i])
            if eq_stable[i, j]:
                out[i, j] = REGIONS.index("bistable" if modes else "stable")
            elif len(modes) >= 2:
                out[i, j] = REGIONS.index("two stable cycles")
            elif modes:
                out[i, j] = REGIONS.index("lateral shimmy" if modes[0] == "lateral"
                                          else "torsional shimmy")
            else:
                out[i, j] = REGIONS.index("no stable state found")
    return out


def stability_atlas(model, p, v_range: tuple[float, float] = (5.0, 100.0),
                    fz_range: tuple[float, float] = (1e4, 2e5), n_slices: int = 12,
                    n_v: int = 200, settings: CycleSettings | None = None, workers: int = 1,
                    shimmy_map=None, references: dict | None = None,
                    fold_curves: bool = True, progress: bool = False) -> StabilityAtlas:
    """The :class:`StabilityAtlas` of ``model`` at parameters ``p`` in the (V, Fz) window.

    ``workers`` > 1 computes the cycle slices in a process pool. ``shimmy_map``: a
    :class:`ShimmyMap` of the window drawn beneath; ``references``: label -> (V, Fz) curves
    (e.g. the linear5 boundary) drawn for comparison.
    """
    if not (0 < v_range[0] < v_range[1]):
        raise ValueError(f"v_range = {v_range} must satisfy 0 < V_min < V_max [m/s]")
    if not (0 <= fz_range[0] < fz_range[1]):
        raise ValueError(f"fz_range = {fz_range} must satisfy 0 <= Fz_min < Fz_max [N]")
    if n_slices < 2 or n_v < 2:
        raise ValueError(f"n_slices = {n_slices} and n_v = {n_v} must be >= 2")
    settings = settings or CycleSettings(ntst=30, h0=0.05, h_max=0.4, max_steps=200)
    p = np.asarray(p, dtype=float)
    notes: list[str] = []
    timings = {}
    t0 = time.perf_counter()
    curves = _hopf_curves(model, p, v_range, fz_range, notes)
    timings["Hopf curves"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fz = np.linspace(fz_range[0], fz_range[1], n_slices)
    slices: dict[float, list[CycleBranch]] = {}
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        from ..nonlinear.maps import manifest_path

        with ProcessPoolExecutor(workers) as pool:
            futs = [pool.submit(_slice_task, manifest_path(model), p, float(f), v_range, settings)
                    for f in fz]
            results = [f.result() for f in _progress(futs, progress)]
    else:
        results = [_slice(model, p, float(f), v_range, settings) for f in _progress(fz, progress)]
    for f, brs, more in results:
        slices[float(f)] = brs
        notes += more
    timings["cycle slices"] = time.perf_counter() - t0
    special = []
    for c in curves:
        for s in c.special:
            special.append({"kind": s.kind, "V": s.along, "Fz": s.locate,
                            "converged": s.converged})
    lpcs = []
    for f, brs in slices.items():
        for br in brs:
            for s in br.special:
                if s.kind in ("LPC", "PD", "NS"):
                    special.append({"kind": s.kind, "V": s.parameter, "Fz": f,
                                    "mode": _mode_of(br)})
                    if s.kind == "LPC" and s.located:
                        lpcs.append((br, s, f))
    t0 = time.perf_counter()
    folds = []
    if fold_curves:
        from .cycle_folds import fold_curve

        for br, s, f in lpcs:
            if any(_near_fold(fc, s.parameter, f, v_range, fz_range) for fc in folds):
                continue
            fc = fold_curve(model, br, s, "Fz", fz_range, v_range, max_steps=80)
            folds.append({"V": fc.first_values, "Fz": fc.second_values, "status": list(fc.status)})
    timings["fold curves"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    v = np.linspace(v_range[0], v_range[1], n_v)
    regions = classify(model, p, v, fz, slices)
    timings["regions"] = time.perf_counter() - t0
    hopf = [{"V": c.along_values, "Fz": c.locate_values, "l1": c.l1,
             "criticality": list(c.criticality), "mode": _main_mode(c.mode)} for c in curves]
    return StabilityAtlas(model.name, model.hash, dict(zip(model.param_names, map(float, p),
                                                           strict=True)),
                          v, fz, regions, hopf, folds, special, notes, timings,
                          [b for f in fz for b in slices[float(f)]], shimmy_map,
                          dict(references or {}))


def _main_mode(modes: list[str]) -> str:
    return max(set(modes), key=modes.count) if modes else ""


def _near_fold(fc: dict, v: float, fz: float, v_range, fz_range) -> bool:
    dv = (np.asarray(fc["V"]) - v) / np.ptp(v_range)
    df = (np.asarray(fc["Fz"]) - fz) / np.ptp(fz_range)
    return bool(np.min(np.hypot(dv, df)) < 1e-2)


def _progress(items, progress: bool):
    if not progress:
        return items
    from tqdm import tqdm

    return tqdm(items, desc="cycle slices", unit="slice", leave=False)
