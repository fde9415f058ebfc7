"""Benchmark: Hopf curves across V = 1..100 m/s (Fz in [0, 2e5] N), one core.

For each model: the Hopf points at 12 velocities (``boundary`` + Newton refinement), then
every Hopf curve continued across the window with its l1 and special points, against a
baseline measured in the same run: ``stability_boundary`` at as many velocities as the
curves have points (the same curve as a dense set of 1e-6 root solves, without l1).
Prints wall times (best of 3), the ratio, and the deterministic counts (continuation steps,
corrector iterations). Run: ``python bench/bench_hopf.py [model ...]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys  # noqa: E402

import numpy as np  # noqa: E402
from timing import best_of  # noqa: E402  (bench/timing.py)

import nlgshimmy  # noqa: E402
from nlgshimmy.analysis.bifurcation.hopf_result import hopf_analysis  # noqa: E402
from nlgshimmy.analysis.linear.boundary import stability_boundary  # noqa: E402

SEEDS = np.linspace(1.0, 100.0, 12)  # velocities whose boundary crossings seed the curves


def bench(name: str) -> None:
    m = nlgshimmy.load(name)
    t_hopf, res = best_of(lambda: hopf_analysis(m, SEEDS, locate_range=(0.0, 2e5)))
    n_pts = sum(len(c) for c in res.curves)
    V = np.linspace(1.0, 100.0, max(n_pts, 2))
    t_bnd, _ = best_of(lambda: stability_boundary(m, V, locate_range=(0.0, 2e5)))
    print(f"{name}: {len(res.curves)} Hopf curve(s), {n_pts} points, "
          f"{sum(c.steps for c in res.curves)} continuation steps, "
          f"{len(res.special)} special point(s), statuses {[c.status for c in res.curves]}")
    t = res.timings_s
    print(f"  hopf_analysis {t_hopf:.3f} s (boundary seeds {t['boundary']:.3f} s, points "
          f"{t['points']:.3f} s, curves {t['curves']:.3f} s); boundary at {len(V)} velocities "
          f"{t_bnd:.3f} s; ratio hopf / boundary = {t_hopf / t_bnd:.2f}")
    for c in res.curves:
        crit = {k: c.criticality.count(k) for k in sorted(set(c.criticality))}
        modes = "/".join(sorted(set(c.mode)))
        print(f"    {modes}: V {c.along_values.min():.4g}..{c.along_values.max():.4g},"
              f" Fz {c.locate_values.min():.6g}..{c.locate_values.max():.6g} N, l1 "
              f"{c.l1.min():.3g}..{c.l1.max():.3g}, {crit}")
    for s in res.special:
        print(f"    {s.kind} at V = {s.along:.6g} m/s, Fz = {s.locate:.7g} N")


if __name__ == "__main__":
    for name in sys.argv[1:] or ["nonlinear5", "nonlinear9", "coulomb9"]:
        bench(name)
