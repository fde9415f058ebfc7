"""Benchmark: minimum c_psi for a 0.1 1/s margin over V = 5-100 m/s, Fz = 0-200 kN (Table 1).

For linear5 and nonlinear5, on one core: ``solve_design`` (IPOPT + exact eigenvalue gradients,
exchange over the envelope's worst points) against a brute-force sweep of c_psi in the same
run. The brute force calls ``stability_boundary`` with ``neutral_tol = -sigma`` (the margin
line Re = -0.1 1/s) over ``--bf-nv`` speeds for each c_psi of a uniform sweep (step
``--step``), a c_psi being feasible when no speed has an eigenvalue above -sigma anywhere in
[0, 200 kN]; the first feasible sweep value is then bisected to 1e-7 relative. Where no swept
value is feasible (nonlinear5) the sweep reports the smallest worst-case real part + sigma
over its values (from the same boundary grids). Counts are deterministic: Fz line searches
(one speed each: a boundary row or a design-search line) and eigen-decompositions.
Run: ``python bench/bench_design.py [--step 100] [--bf-nv 400]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import nlgshimmy  # noqa: E402
from nlgshimmy.analysis.design import (  # noqa: E402
    DesignProblem,
    DesignVariable,
    Envelope,
    Margin,
    solve_design,
)
from nlgshimmy.analysis.linear.boundary import STABLE, make_slices, stability_boundary  # noqa: E402

SIGMA = 0.1
C_MAX = 2e4


class Counting:
    """Model proxy counting Jacobian evaluations (= eigen-decompositions in the boundary)."""

    def __init__(self, model):
        self._m, self.calls = model, 0

    def __getattr__(self, name):
        return getattr(self._m, name)

    def jac_x(self, x, p):
        self.calls += 1
        return self._m.jac_x(x, p)


def brute_force(model, step: float, n_v: int):
    cm = Counting(model)
    V = np.geomspace(5.0, 100.0, n_v)
    lines = 0

    def feasible(c):
        nonlocal lines
        p = model.param_vector(c_psi=float(c))
        lines += V.size
        res = stability_boundary(cm, V, "V", "Fz", p, locate_range=(0.0, 2e5), neutral_tol=-SIGMA)
        return all(s == STABLE for s in res.status)

    def worst_q(c):
        p = model.param_vector(c_psi=float(c))
        lam = make_slices(cm, "V", V, "Fz", p, np.linspace(0.0, 2e5, 41)).grid_spectra()
        return float(np.nanmax(lam.real)) + SIGMA

    t0 = time.perf_counter()
    sweep = np.arange(0.0, C_MAX + step / 2, step)
    first = next((c for c in sweep if feasible(c)), None)
    if first is None:
        qs = [worst_q(c) for c in sweep]
        k = int(np.argmin(qs))
        return {"feasible": False, "c_psi": float(sweep[k]), "best_q": qs[k], "values": sweep.size,
                "lines": lines, "eig": cm.calls, "time_s": time.perf_counter() - t0}
    lo, hi = max(first - step, 0.0), first
    n_bis = 0
    while hi - lo > 1e-7 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
        n_bis += 1
    return {"feasible": True, "c_psi": hi, "values": int(np.searchsorted(sweep, first)) + 1 + n_bis,
            "lines": lines, "eig": cm.calls, "time_s": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=100.0, help="c_psi sweep step [N m s/rad]")
    ap.add_argument("--bf-nv", type=int, default=400, help="speeds of the brute-force boundaries")
    args = ap.parse_args()
    for name in ("linear5", "nonlinear5"):
        m = nlgshimmy.load(name)
        prob = DesignProblem(m, m.param_vector(), [DesignVariable("c_psi", 0.0, C_MAX)],
                             Envelope.box((5.0, 100.0), (0.0, 2e5)), Margin("abscissa", SIGMA),
                             weights={"c_psi": 1.0})
        solve_design(prob, boundaries=False)  # warm-up (imports, IPOPT load)
        t0 = time.perf_counter()
        res = solve_design(prob, boundaries=False)
        t_opt = time.perf_counter() - t0
        bf = brute_force(m, args.step, args.bf_nv)
        c = res.counts
        w = res.worst_points[0]
        print(f"{name}: design {res.status}: c_psi = {res.design['c_psi']:.8g} N m s/rad, max q = "
              f"{res.max_margin:.3g} 1/s at V = {w['V']:.5g} m/s, Fz = {w['Fz']:.6g} N ({w['mode']}, "
              f"{w['frequency_Hz']:.3g} Hz)")
        print(f"  solve_design: {t_opt:.3f} s, {len(res.history)} exchange iterations, "
              f"{c['fz_line_searches']} Fz line searches, {c['eigen_decompositions']} "
              f"eigen-decompositions, {c['gradient_points']} gradient points")
        if bf["feasible"]:
            rel = res.design["c_psi"] / bf["c_psi"] - 1
            print(f"  brute force: c_psi = {bf['c_psi']:.8g} (relative difference {rel:.2e}), "
                  f"{bf['values']} c_psi values, {bf['lines']} boundary rows (Fz line searches), "
                  f"{bf['eig']} eigen-decompositions, {bf['time_s']:.3f} s")
        else:
            print(f"  brute force: no feasible c_psi in the sweep [0, {C_MAX:g}] ({bf['values']} values); "
                  f"best worst-case q = {bf['best_q']:.4g} 1/s at c_psi = {bf['c_psi']:g}; "
                  f"{bf['lines']} boundary rows, {bf['eig']} eigen-decompositions, {bf['time_s']:.3f} s")
        print(f"  ratio brute force / design: time {bf['time_s'] / t_opt:.1f}x, eigen-decompositions "
              f"{bf['eig'] / c['eigen_decompositions']:.1f}x, line searches "
              f"{bf['lines'] / max(c['fz_line_searches'], 1):.1f}x")


if __name__ == "__main__":
    main()
