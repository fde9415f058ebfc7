"""Shimmy map throughput: per-run times over a 10 x 10 grid, the 1 -> 2 worker speedup, and a
50 x 50 map on 2 workers.

Per run (serial, in process): every point of the sub-grid (default 10 x 10) with the
generated run routine and with the CVODES baseline (Adams rtol 1e-6) in the same run: median
and worst time per run, their ratio, and the median / worst steps and f evaluations per run
(deterministic). Speedup: a map with 1 and 2 local worker processes, by default the headline
n x n map itself (a small map understates it: the worker start-up is a larger share).
Headline: the n x n map on 2 workers (process pool, worker start-up included). Multi-start
cost: the sub-grid map from the paper's start alone and with ``--starts`` (default the
recommended psi0=0.01,0.05,0.2 delta0=0.01), serial, in the same process: runs per point,
the time ratio and the ratio of integrator steps (deterministic), and the multistable points
found. SIMD lanes: the sub-grid's runs one by one (``simulate``) and in lanes
(``simulate_many``, what maps use) in the same process, interleaved ``--repeat`` times: the
time ratio, the lane width and vector unit, whether every run is identical and the minor page
faults per run in lanes (getrusage: a count that moves little with the load); and, under
callgrind (``bench/instructions.py``, skipped without valgrind or with ``--skip-instructions``),
the instructions of a 4 x 4 grid's runs in lanes as a map task runs them (valgrind hides
AVX-512: the x86-64-v3 library, also 8 lanes), a count that does not move with the machine's load.
Usage: ``python bench/bench_map.py [--model coulomb9] [--n 50] [--n-per-run 10]
[--n-speedup N] [--dask] [--skip-baseline] [--starts "psi0=... delta0=..." | --starts none]
[--only-starts] [--only-lanes] [--repeat 3] [--skip-instructions]``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

import nlgshimmy
from nlgshimmy.analysis.nonlinear.attractors import RECOMMENDED_STARTS, parse_starts
from nlgshimmy.analysis.nonlinear.maps import plan_map, run_map
from nlgshimmy.analysis.nonlinear.run_driver import batch_lanes
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate, simulate_many

sys.path.insert(0, str(Path(__file__).resolve().parent))
from instructions import batch_instructions  # noqa: E402  (bench/instructions.py)

V_RANGE = (5.0, 100.0)
FZ_RANGE = (1e4, 2e5)


def timed_map(model, n: int, workers: int, dask: bool = False):
    plan = plan_map(model, np.linspace(*V_RANGE, n), np.linspace(*FZ_RANGE, n))
    t0 = time.perf_counter()
    result = run_map(plan, None, workers=workers, dask_local=dask, progress=False)
    return time.perf_counter() - t0, result


def per_run(model, n: int, sim: SimulationOptions) -> dict:
    """Serial per-point times [s] and counters over the n x n sub-grid."""
    times, steps, fevals, classes = [], [], [], []
    for v in np.linspace(*V_RANGE, n):
        for f in np.linspace(*FZ_RANGE, n):
            p = model.param_vector(V=v, Fz=f)
            t0 = time.perf_counter()
            r = simulate(model, p, sim)
            times.append(time.perf_counter() - t0)
            steps.append(r.counters.get("steps", 0))
            fevals.append(r.counters.get("f_evals", 0))
            classes.append(r.metrics().classification)
    return {"t": np.array(times), "steps": np.array(steps), "f": np.array(fevals), "classes": classes}


def multi_start_cost(model, n: int, starts_text: str) -> None:
    """Serial n x n map from the paper's start alone and with the extra starts: the cost line."""
    V, F = np.linspace(*V_RANGE, n), np.linspace(*FZ_RANGE, n)
    single = plan_map(model, V, F)
    multi = plan_map(model, V, F, starts=parse_starts(starts_text))
    t0 = time.perf_counter()
    one = run_map(single, None, workers=1, progress=False).dataset
    t1 = time.perf_counter()
    many = run_map(multi, None, workers=1, progress=False)
    t2 = time.perf_counter()
    steps_1 = int(one["n_steps"].sum())
    steps_m = int(many.dataset["start_n_steps"].sum())
    labels = ", ".join(s.label for s in multi.all_starts)
    print(f"MULTI-START {model.name} {n}x{n} map, starts {labels}: {multi.runs_per_point} runs per point; "
          f"1 worker {t2 - t1:.1f} s vs single start {t1 - t0:.1f} s (x{(t2 - t1) / (t1 - t0):.2f}); "
          f"integrator steps x{steps_m / steps_1:.2f} ({steps_m} vs {steps_1}); "
          f"{int(many.multistable().sum())} of {n * n} points multistable")


def vector_unit(model, lanes: int) -> str:
    """The vector unit the lanes run on, from the run library's target level (8 lanes are
    AVX-512's 64-byte vectors or AVX2's 32-byte ones, docs/codegen.md)."""
    if lanes <= 1:
        return "none: one run at a time"
    targets = getattr(model.entry, "targets", {}) or {}
    level = next((lv for lv, rec in targets.items() if rec["library"] == model.run_library_path.name), "")
    return {"x86-64-v4": "AVX-512", "x86-64-v3": "AVX2"}.get(level, level or "?")


def lanes_vs_scalar(model, n: int, repeat: int) -> None:
    """The n x n sub-grid serially: one simulate per point vs simulate_many (SIMD lanes)."""
    P = np.array([model.param_vector(V=v, Fz=f) for v in np.linspace(*V_RANGE, n)
                  for f in np.linspace(*FZ_RANGE, n)])
    sim = SimulationOptions()
    ts, tb, faults = [], [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        one = [simulate(model, p, sim) for p in P]
        t1 = time.perf_counter()
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        many = simulate_many(model, P, sim)
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
        t2 = time.perf_counter()
        ts.append(t1 - t0)
        tb.append(t2 - t1)
    same = sum(np.array_equal(a.x, b.x) and a.counters == b.counters for a, b in zip(one, many, strict=True))
    f = sum(r.counters["f_evals"] for r in one)
    stiff = sum(r.counters["stiff_steps"] for r in one) / max(1, sum(r.counters["steps"] for r in one))
    lanes = batch_lanes(model)
    print(f"LANES {model.name} {n}x{n}, {lanes} lanes ({vector_unit(model, lanes)}): one by one "
          f"{min(ts):.2f} s, in lanes {min(tb):.2f} s (min of {repeat}); x{min(ts) / min(tb):.2f}; "
          f"{same} of {n * n} runs identical; {f} f evaluations, {stiff:.1%} of steps stiff; "
          f"{min(faults) / (n * n):.0f} page faults per run in lanes (fresh memory the kernel zeroes)")


def lane_instructions(model) -> None:
    """Instructions of the 4 x 4 grid's runs in lanes, under callgrind, as a map task runs them
    (longest first, only the outputs the metrics and limits read)."""
    from nlgshimmy.analysis.nonlinear.maps import longest_first
    from nlgshimmy.analysis.nonlinear.metrics import METRIC_OUTPUTS

    pts = [(v, f) for v in np.linspace(*V_RANGE, 4) for f in np.linspace(*FZ_RANGE, 4)]
    order = longest_first(model, np.array([model.param_vector(V=v, Fz=f) for v, f in pts]))
    got = batch_instructions(model.name, [pts[i] for i in order],
                             outputs=[o for o in METRIC_OUTPUTS if o in model.output_names])
    if got is None:
        print("LANE INSTRUCTIONS skipped: valgrind not installed")
        return
    print(f"LANE INSTRUCTIONS {model.name} 4x4 in lanes as a map task ({got['library']}): "
          f"{got['instructions'] / 1e6:.1f} M instructions, {got['f_evals']} f evaluations, "
          f"{got['steps']} steps, {got['stiff_steps']} stiff")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coulomb9")
    ap.add_argument("--n", type=int, default=50, help="headline grid n x n")
    ap.add_argument("--n-per-run", type=int, default=10, help="sub-grid for the per-run times")
    ap.add_argument("--n-speedup", type=int, default=None,
                    help="grid of the 1- vs 2-worker speedup (default: --n, the headline map)")
    ap.add_argument("--dask", action="store_true", help="use a local dask cluster instead of processes")
    ap.add_argument("--skip-baseline", action="store_true", help="no CVODES per-run baseline")
    ap.add_argument("--starts", default=RECOMMENDED_STARTS,
                    help="extra starts of the multi-start cost line ('none': skip it)")
    ap.add_argument("--only-starts", action="store_true", help="only the multi-start cost line")
    ap.add_argument("--only-lanes", action="store_true", help="only the SIMD-lanes line")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repeats of the lanes line")
    ap.add_argument("--skip-instructions", action="store_true", help="no callgrind count of the lanes")
    a = ap.parse_args()
    m = nlgshimmy.load(a.model)
    k = a.n_per_run
    lanes_vs_scalar(m, k, a.repeat)
    if not a.skip_instructions:
        lane_instructions(m)
    if a.only_lanes:
        return
    if a.starts != "none":
        multi_start_cost(m, k, a.starts)
    if a.only_starts:
        return
    gen = per_run(m, k, SimulationOptions())
    print(f"{a.model} {k}x{k} per run, generated: median {np.median(gen['t']) * 1e3:.1f} ms, worst "
          f"{gen['t'].max() * 1e3:.1f} ms; steps median {np.median(gen['steps']):.0f} / worst "
          f"{gen['steps'].max()}, f evals median {np.median(gen['f']):.0f} / worst {gen['f'].max()}")
    if not a.skip_baseline:
        base = per_run(m, k, SimulationOptions(integrator="cvodes"))
        same = sum(x == y for x, y in zip(gen["classes"], base["classes"], strict=True))
        bt = base["t"]
        print(f"{a.model} {k}x{k} per run, CVODES baseline: median {np.median(bt) * 1e3:.1f} ms, worst "
              f"{bt.max() * 1e3:.1f} ms; steps median {np.median(base['steps']):.0f}, f evals median "
              f"{np.median(base['f']):.0f}; generated / baseline: median {np.median(gen['t'] / bt):.3f}, "
              f"total {gen['t'].sum() / bt.sum():.3f}; same class at {same} of {k * k} points")
    ks = a.n_speedup or a.n
    t1, _ = timed_map(m, ks, 1)
    if ks == a.n:
        t2, res = timed_map(m, ks, 2, a.dask)
        tn = t2
    else:
        t2, _ = timed_map(m, ks, 2, a.dask)
        tn, res = timed_map(m, a.n, 2, a.dask)
    print(f"{a.model} {ks}x{ks} map: 1 worker {t1:.1f} s ({t1 / ks**2 * 1e3:.0f} ms/pt), "
          f"2 workers {t2:.1f} s; speedup {t1 / t2:.2f}x")
    ds = res.dataset
    print(f"{a.model} {a.n}x{a.n} on 2 workers: {tn:.1f} s ({a.n**2 / tn:.1f} pt/s); regions {res.counts()}; "
          f"steps per run median {float(ds['n_steps'].median()):.0f} / worst {int(ds['n_steps'].max())}, "
          f"f evals median {float(ds['n_f_evals'].median()):.0f}")
    print(f"HEADLINE {a.model} {a.n}x{a.n} map on 2 workers: {tn:.1f} s; speedup 1->2 workers "
          f"{t1 / t2:.2f}x on {ks}x{ks} ({'dask' if a.dask else 'processes'}); {k}x{k} per run median "
          f"{np.median(gen['t']) * 1e3:.1f} ms, worst {gen['t'].max() * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
