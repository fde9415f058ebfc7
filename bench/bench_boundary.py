"""Benchmark: stability boundary Fz_crit(V) of 200 velocities to 1e-6 relative, one core.

Compares ``stability_boundary`` (coarse bracket grid + vectorized Illinois) with a dense-grid
approach of equal accuracy measured in the same run: the spectral abscissa on a uniform Fz
grid, the first sign change refined by linear interpolation, with the grid doubled until
every velocity is within 1e-6 of the reference (a tight root solve). A plain threshold grid
(first unstable grid point, no interpolation) would need spacing 1e-6 Fz_crit; its time is
extrapolated from the measured per-point cost. Run: ``python bench/bench_boundary.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402

import numpy as np  # noqa: E402
from timing import best_of  # noqa: E402  (bench/timing.py)

import nlgshimmy  # noqa: E402
from nlgshimmy.analysis.linear.boundary import FZ_MAX, make_slices, stability_boundary  # noqa: E402

RTOL = 1e-6
N_V = 200


def dense_grid(model, V, n):
    """First zero of the spectral abscissa on an n-point Fz grid, linearly interpolated."""
    slices = make_slices(model, "V", V, "Fz", model.param_vector(), np.linspace(0.0, FZ_MAX, n))
    g = slices.grid_spectra().real.max(axis=-1)  # [n_V, n]
    out = np.full(len(V), np.nan)
    for i, row in enumerate(g):
        j = np.flatnonzero((row[:-1] <= 0) & (row[1:] > 0))
        if j.size:
            j = j[0]
            s = slices.locate_values
            out[i] = s[j] - row[j] * (s[j + 1] - s[j]) / (row[j + 1] - row[j])
    return out


def bench(name: str) -> tuple[float, float, int, float]:
    m = nlgshimmy.load(name)
    V = np.linspace(5.0, 100.0, N_V)
    ref = stability_boundary(m, V, rtol=1e-13).critical()
    t_root, res = best_of(lambda: stability_boundary(m, V, rtol=RTOL))
    err_root = np.nanmax(np.abs(res.critical() / ref - 1))
    n, t_grid = 64, None
    while n <= 1 << 16:
        t_grid, fz = best_of(lambda n=n: dense_grid(m, V, n), repeat=1)
        err = np.nanmax(np.abs(fz / ref - 1))
        if err <= RTOL:
            break
        n *= 2
    per_point = t_grid / (n * N_V)
    threshold_points = FZ_MAX / (RTOL * np.nanmin(ref))  # spacing 1e-6 Fz_crit over [0, FZ_MAX]
    t_threshold = per_point * threshold_points * N_V
    print(f"{name}: root finder {t_root:.3f} s (max rel. error {err_root:.1e}, "
          f"{len(res.crossings)} crossings); dense grid with interpolation needs n = {n} points/V: "
          f"{t_grid:.2f} s (error {err:.1e}, {per_point * 1e6:.1f} us/point) -> ratio "
          f"{t_grid / t_root:.1f}x; threshold grid ({threshold_points:.2g} points/V) extrapolated "
          f"{t_threshold:.0f} s -> ratio {t_threshold / t_root:.0f}x")
    return t_root, t_grid / t_root, n, t_threshold / t_root


if __name__ == "__main__":
    names = sys.argv[1:] or ["linear5", "nonlinear5"]
    results = {n: bench(n) for n in names}
    head = "; ".join(f"{n}: {t:.3f} s (goal 0.5 s), {r:.1f}x faster than interpolated grid (n={k}), "
                     f"{q:.0f}x than threshold grid" for n, (t, r, k, q) in results.items())
    print(f"200 velocities to 1e-6: {head}")
