"""Shimmy map throughput: a 50 x 50 map on 2 workers and the 1 -> 2 worker speedup.

The speedup is measured on a sub-grid (default 10 x 10) with 1 and 2 local worker processes in
the same run; the headline map uses 2 workers (process pool, worker start-up included). Usage:
``python bench/bench_map.py [--model coulomb9] [--n 50] [--n-speedup 10] [--dask]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import nlgshimmy
from nlgshimmy.analysis.nonlinear.maps import plan_map, run_map

V_RANGE = (5.0, 100.0)
FZ_RANGE = (1e4, 2e5)


def timed_map(model, n: int, workers: int, dask: bool = False) -> tuple[float, dict]:
    plan = plan_map(model, np.linspace(*V_RANGE, n), np.linspace(*FZ_RANGE, n))
    t0 = time.perf_counter()
    result = run_map(plan, None, workers=workers, dask_local=dask, progress=False)
    return time.perf_counter() - t0, result.counts()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coulomb9")
    ap.add_argument("--n", type=int, default=50, help="headline grid n x n")
    ap.add_argument("--n-speedup", type=int, default=10, help="sub-grid for the 1 vs 2 worker ratio")
    ap.add_argument("--dask", action="store_true", help="use a local dask cluster instead of processes")
    a = ap.parse_args()
    m = nlgshimmy.load(a.model)
    t1, _ = timed_map(m, a.n_speedup, 1)
    t2, _ = timed_map(m, a.n_speedup, 2, a.dask)
    k = a.n_speedup**2
    print(f"{a.model} {a.n_speedup}x{a.n_speedup}: 1 worker {t1:.1f} s ({t1 / k * 1e3:.0f} ms/pt), "
          f"2 workers {t2:.1f} s; speedup {t1 / t2:.2f}x")
    tn, counts = timed_map(m, a.n, 2, a.dask)
    print(f"{a.model} {a.n}x{a.n} on 2 workers: {tn:.1f} s ({a.n**2 / tn:.1f} pt/s); regions {counts}")
    print(f"HEADLINE {a.model} {a.n}x{a.n} map on 2 workers: {tn:.1f} s; speedup 1->2 workers "
          f"{t1 / t2:.2f}x ({'dask' if a.dask else 'processes'})")


if __name__ == "__main__":
    main()
