"""How far the parameters the paper does not give move the Case 4 (coulomb9) shimmy boundary.

For each parameter variant and each speed, the onset load Fz_crit(V) [N] (lowest Fz with
shimmy: any class but stable / decaying) is bracketed by bisection on Fz with full 30 s runs of
the paper's protocol (start "paper", or ``--start static``). The Case 4 maps are monotone in Fz
at these speeds (stable below, shimmy above), which the bracketing assumes; a variant whose
bracket ends are not (no shimmy, shimmy) is reported as outside the bracket.

``python bench/case4_boundary_sensitivity.py [--model coulomb9] [--speeds 20,40,60]
[--steps 6] [--workers 2] [--start paper]``. Prints one row per variant: Fz_crit at each speed
[kN] and the change from the baseline [kN]; the resolution is (hi - lo) / 2^steps.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

#: (label, parameter overrides): each unknown parameter halved/doubled or over its plausible range
VARIANTS = [
    ("baseline", {}),
    ("airframe_mass_ratio 0.3", {"airframe_mass_ratio": 0.3}),
    ("airframe_mass_ratio 3", {"airframe_mass_ratio": 3.0}),
    ("m_u 25 kg", {"m_u": 25.0}),
    ("m_u 100 kg", {"m_u": 100.0}),
    ("l_u 1.8 m", {"l_u": 1.8}),
    ("l_u 2.3 m", {"l_u": 2.3}),
    ("l_b 1.0 m", {"l_b": 1.0}),
    ("l_b 1.6 m", {"l_b": 1.6}),
    ("b0 0.1 m", {"b0": 0.1}),
    ("b0 0.4 m", {"b0": 0.4}),
    ("tyre_scale 3", {"tyre_scale": 3.0}),
    ("tyre_scale 8", {"tyre_scale": 8.0}),
    ("v_eps 3e-5 m/s", {"v_eps": 3e-5}),
    ("v_eps 3e-4 m/s", {"v_eps": 3e-4}),
    ("axial_friction 1", {"axial_friction": 1.0}),
]


def _shimmy(model, base, V: float, Fz: float, over: dict, start: str) -> bool:
    from nlgshimmy.analysis.nonlinear.metrics import NO_SHIMMY
    from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate

    p = model.param_vector(base, V=V, Fz=Fz, **over)
    return simulate(model, p, SimulationOptions(start=start)).metrics().classification not in NO_SHIMMY


def onset(task) -> tuple[str, float, float | None, int]:
    """(label, V, Fz_crit [N] or None if outside the bracket, runs)."""
    import nlgshimmy
    from nlgshimmy.model.parameters import load_parameter_set

    name, label, over, V, lo, hi, steps, start = task
    model = nlgshimmy.load(name)
    base = load_parameter_set("seed-table1")
    if _shimmy(model, base, V, lo, over, start):
        return label, V, None, 1
    runs = 2
    if not _shimmy(model, base, V, hi, over, start):
        return label, V, None, runs
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        runs += 1
        if _shimmy(model, base, V, mid, over, start):
            hi = mid
        else:
            lo = mid
    return label, V, 0.5 * (lo + hi), runs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coulomb9")
    ap.add_argument("--speeds", default="20,40,60", help="V [m/s], comma separated")
    ap.add_argument("--lo", type=float, default=2e4, help="bracket low end Fz [N]")
    ap.add_argument("--hi", type=float, default=1.6e5, help="bracket high end Fz [N]")
    ap.add_argument("--steps", type=int, default=6, help="bisection steps")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--start", choices=("paper", "static"), default="paper")
    ap.add_argument("--only", default=None, help="comma-separated variant labels (prefix match)")
    a = ap.parse_args(argv)
    import nlgshimmy

    nlgshimmy.load(a.model)  # build once before the workers start
    speeds = [float(v) for v in a.speeds.split(",")]
    variants = VARIANTS
    if a.only:
        keys = [k.strip() for k in a.only.split(",")]
        variants = [v for v in VARIANTS if v[0] == "baseline" or any(v[0].startswith(k) for k in keys)]
    tasks = [(a.model, lab, over, V, a.lo, a.hi, a.steps, a.start) for lab, over in variants for V in speeds]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as ex:
        res = list(ex.map(onset, tasks))
    table = {(lab, V): fz for lab, V, fz, _ in res}
    runs = sum(r[3] for r in res)
    res_kn = (a.hi - a.lo) / 2**a.steps / 1e3
    print(f"{a.model}, start {a.start}: Fz_crit [kN] (onset of shimmy), bisection resolution "
          f"{res_kn:.1f} kN; {runs} runs of 30 s in {time.perf_counter() - t0:.0f} s")
    head = " | ".join(f"V={V:g}" for V in speeds)
    print(f"| variant | {head} | change vs baseline [kN] |")
    print("|---|" + "---|" * len(speeds) + "---|")
    for lab, _ in variants:
        vals = [table[(lab, V)] for V in speeds]
        base_vals = [table[("baseline", V)] for V in speeds]
        cells = " | ".join("outside" if v is None else f"{v / 1e3:.1f}" for v in vals)
        delta = ", ".join("-" if v is None or b is None else f"{(v - b) / 1e3:+.1f}"
                          for v, b in zip(vals, base_vals, strict=True))
        print(f"| {lab} | {cells} | {delta} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
