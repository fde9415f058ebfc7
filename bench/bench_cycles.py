"""Benchmark: limit-cycle branches and the stability atlas against time integration.

1. A 100-point cycle branch of ``nonlinear5`` (Fz = 100 kN, from the torsional Hopf point
   near V = 8 m/s, ntst = 40, ncol = 4, h_max = 0.05 so the branch takes exactly 100
   steps) on one core, against a baseline in the same run: one 30 s time integration at
   the branch's middle point (the cost of one map point). Deterministic counts: points,
   corrector iterations, Jacobian evaluations.
2. ``--atlas``: the atlas of Figs. 12-14's window (V 5..100 m/s, Fz 10..200 kN) on
   ``--workers`` processes, against the time of a 50 x 50 time-integration map of the same
   window on as many workers, *measured* on an n x n sub-grid (``--map-n``, default 8) and
   scaled by 2500 / n^2 (map points cost about the same everywhere; the sub-grid spans the
   whole window).

3. ``--coulomb9``: the goal branch of ``nlgshimmy cycles --model coulomb9 --free Fz --at
   85000 --set V=50 --range 1e4:2e5`` at its defaults (adaptive mesh from ntst 40, 100
   steps, the doubled-mesh check of 4 points): its CPU time, its fold against the uniform
   ntst-160 branch computed in the same run (``--no-reference`` skips that one), and its
   stable leg's delta amplitude at 80 kN against a 20 s time integration started on it.

4. ``--probe-cost``: what the settled-run probes add to the atlas of the window: the
   12-slice atlas on one core with ``--probes 0`` and with the default probes, alternately
   ``--repeat`` times in one process (CPU times; the ratio is the claim, the machine's load
   moves both alike).

Run: ``taskset -c 0 python bench/bench_cycles.py`` (branch, one core),
``python bench/bench_cycles.py --atlas --model nonlinear5 --workers 2`` (``--probes 0``: the
atlas from Hopf branches only, as before settled-run probes existed) and
``taskset -c 0 python bench/bench_cycles.py --coulomb9``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import nlgshimmy  # noqa: E402
from nlgshimmy.analysis.bifurcation.atlas import PROBES, stability_atlas  # noqa: E402
from nlgshimmy.analysis.bifurcation.cycle_check import check_branch  # noqa: E402
from nlgshimmy.analysis.bifurcation.cycles import (  # noqa: E402
    CycleProblem,
    CycleSettings,
    cycle_at,
    cycle_branch,
)
from nlgshimmy.analysis.nonlinear.maps import plan_map, run_map  # noqa: E402
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate  # noqa: E402

V_RANGE = (5.0, 100.0)
FZ_RANGE = (1e4, 2e5)


def bench_branch(model_name: str) -> None:
    m = nlgshimmy.load(model_name)
    p = m.param_vector(Fz=1e5, V=8.0)
    settings = CycleSettings(max_steps=100, h_max=0.05)
    cycle_branch(m, p, "V", start="hopf", lower=1.0, upper=100.0,
                 settings=CycleSettings(max_steps=2))  # warm-up: maps and Hopf code loaded
    counter = {"jac": 0}
    original = CycleProblem.jacobian

    def counted(self, u):
        counter["jac"] += 1
        return original(self, u)

    CycleProblem.jacobian = counted
    t0, c0 = time.perf_counter(), time.process_time()
    br = cycle_branch(m, p, "V", start="hopf", lower=1.0, upper=100.0, settings=settings)
    t_branch, c_branch = time.perf_counter() - t0, time.process_time() - c0
    CycleProblem.jacobian = original
    q = p.copy()
    q[m.param_names.index("V")] = br.parameter[len(br) // 2]
    t0, c0 = time.perf_counter(), time.process_time()
    simulate(m, q)
    t_sim, c_sim = time.perf_counter() - t0, time.process_time() - c0
    print(f"{model_name}: {len(br)} cycles (status {br.status}) in {t_branch:.2f} s "
          f"({t_branch / len(br) * 1e3:.1f} ms/cycle); corrector iterations "
          f"{int(np.sum(br.iterations))}, Jacobian calls {counter['jac']}; special "
          f"{[s.kind for s in br.special]}")
    print(f"  CPU time: branch {c_branch:.2f} s, one 30 s time integration {c_sim:.2f} s "
          f"(wall {t_sim:.2f} s); branch / run = {c_branch / c_sim:.1f} (CPU)")
    print(f"HEADLINE {model_name} 100-point cycle branch: {t_branch:.2f} s wall, "
          f"{c_branch:.2f} s CPU")


def _fold(br) -> float:
    folds = [s.parameter for s in br.special if s.kind == "LPC"]
    return folds[0] if folds else float("nan")


def bench_coulomb9(reference: bool) -> None:
    m = nlgshimmy.load("coulomb9")
    p = m.param_vector(V=50.0, Fz=85000.0)
    cycle_branch(m, p, "Fz", start="hopf", settings=CycleSettings(max_steps=2))  # warm-up
    c0 = time.process_time()
    br = cycle_branch(m, p, "Fz", start="hopf", lower=1e4, upper=2e5)
    check_branch(m, br, 4)
    cpu = time.process_time() - c0
    print(br.summary())
    pr = CycleProblem(m, p, "Fz")
    u = cycle_at(pr, br, 80e3, stable_only=True)
    i = m.state_names.index("delta")
    run = simulate(m, m.param_vector(V=50.0, Fz=80e3), SimulationOptions(t_end=20.0, window=1.0),
                   x0=pr.system.states(u)[0, 0])
    d_run = 0.5 * np.ptp(run.x[i, run.window_mask()])
    d_cyc = pr.amplitudes(u)[i]
    line = (f"HEADLINE coulomb9 branch at its defaults (with the doubled-mesh check): {cpu:.1f} s "
            f"CPU, ntst {br.ntst.min()}-{br.ntst.max()}, fold {_fold(br):.1f} N, delta at 80 kN "
            f"{d_cyc:.5f} rad (20 s run from it: {d_run:.5f}, {100 * (d_cyc / d_run - 1):+.2f} %)")
    if reference:
        c0 = time.process_time()
        ref = cycle_branch(m, p, "Fz", start="hopf", lower=1e4, upper=2e5,
                           settings=CycleSettings(ntst=160, adapt=False))
        cpu_ref = time.process_time() - c0
        line += (f"; uniform ntst 160: fold {_fold(ref):.1f} N in {cpu_ref:.1f} s CPU (fold "
                 f"differs by {100 * abs(_fold(br) / _fold(ref) - 1):.2g} %)")
    print(line)


def bench_atlas(model_name: str, workers: int, map_n: int, slices: int, probes: int) -> None:
    m = nlgshimmy.load(model_name)
    p = m.param_vector()
    import resource

    def cpu():  # this process and its finished worker processes
        own = resource.getrusage(resource.RUSAGE_SELF)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime

    t0, c0 = time.perf_counter(), cpu()
    atlas = stability_atlas(m, p, V_RANGE, FZ_RANGE, n_slices=slices, workers=workers, probes=probes)
    t_atlas, c_atlas = time.perf_counter() - t0, cpu() - c0
    print(atlas.summary())
    plan = plan_map(m, np.linspace(*V_RANGE, map_n), np.linspace(*FZ_RANGE, map_n))
    t0, c0 = time.perf_counter(), cpu()
    run_map(plan, None, workers=workers, progress=False)
    t_sub, c_sub = time.perf_counter() - t0, cpu() - c0
    t_map, c_map = t_sub * 2500 / map_n**2, c_sub * 2500 / map_n**2
    print(f"  time-integration map {map_n}x{map_n} on {workers} workers: {t_sub:.1f} s wall, "
          f"{c_sub:.1f} s CPU -> 50x50 estimate {t_map:.0f} s wall, {c_map:.0f} s CPU")
    print(f"HEADLINE {model_name} atlas ({slices} slices, {probes} probes) on {workers} workers: "
          f"{t_atlas:.1f} s "
          f"wall, {c_atlas:.1f} s CPU; 50x50 map estimate {t_map:.0f} s wall, {c_map:.0f} s CPU; "
          f"ratio map/atlas {t_map / t_atlas:.1f} (wall), {c_map / c_atlas:.1f} (CPU)")


def bench_probe_cost(model_name: str, repeat: int) -> None:
    m = nlgshimmy.load(model_name)
    p = m.param_vector()
    stability_atlas(m, p, (20.0, 30.0), (8e4, 1e5), n_slices=2, n_v=5, probes=1)  # warm-up
    cpu: dict[int, list[float]] = {0: [], PROBES: []}
    for _ in range(repeat):
        for probes in cpu:
            c0 = time.process_time()
            atlas = stability_atlas(m, p, V_RANGE, FZ_RANGE, n_slices=12, probes=probes)
            cpu[probes].append(time.process_time() - c0)
            print(f"{model_name} --probes {probes}: {cpu[probes][-1]:.1f} s CPU, regions "
                  f"{atlas.counts()}", flush=True)
    ratios = [a / b for a, b in zip(cpu[PROBES], cpu[0], strict=True)]
    print(f"HEADLINE {model_name} atlas CPU with --probes {PROBES} / --probes 0: "
          + ", ".join(f"{r:.2f}" for r in ratios) + f" (load {os.getloadavg()[0]:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="nonlinear5")
    ap.add_argument("--atlas", action="store_true", help="the atlas benchmark instead of the branch")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--map-n", type=int, default=8)
    ap.add_argument("--slices", type=int, default=12)
    ap.add_argument("--probes", type=int, default=PROBES,
                    help=f"settled-run probe velocities per slice (default {PROBES}; 0: Hopf branches only)")
    ap.add_argument("--coulomb9", action="store_true", help="the coulomb9 goal branch")
    ap.add_argument("--probe-cost", action="store_true",
                    help="the atlas's CPU with and without the settled-run probes, one process")
    ap.add_argument("--repeat", type=int, default=2, help="with --probe-cost: rounds")
    ap.add_argument("--no-reference", action="store_true",
                    help="with --coulomb9: skip the uniform ntst-160 reference branch")
    a = ap.parse_args()
    if a.coulomb9:
        bench_coulomb9(not a.no_reference)
    elif a.probe_cost:
        bench_probe_cost(a.model, a.repeat)
    elif a.atlas:
        bench_atlas(a.model, a.workers, a.map_n, a.slices, a.probes)
    else:
        bench_branch(a.model)


if __name__ == "__main__":
    main()
