"""One 30 s shimmy simulation: compiled CVODES path vs the naive path, same model, same run.

Naive path: ``sympy.lambdify`` of the model's mass matrix and forcing to numpy, a numpy solve
per call, scipy ``solve_ivp(method="Radau")`` with its finite-difference Jacobian. Accuracy of
each = relative error of the psi and delta amplitudes (last 5 s) against a tight reference
(CVODES BDF, reltol 1e-10, abstol 1e-12). Usage: ``python bench/bench_simulate.py [--model
coulomb9] [--velocity 50] [--fz 1.5e5] [--repeat 5] [--skip-naive]``. Last line: headline.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import nlgshimmy
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, initial_state, simulate


def _amp_error(m, ref) -> float:
    return max(abs(m.psi_amp / ref.psi_amp - 1), abs(m.delta_amp / ref.delta_amp - 1))


def naive_run(name: str, p: np.ndarray, x0: np.ndarray, t_end: float, rtol: float, atol: float):
    """lambdify + solve_ivp Radau; returns (seconds, psi amplitude, delta amplitude)."""
    import sympy as sp
    from scipy.integrate import solve_ivp

    from nlgshimmy.model import get_model

    sm = get_model(name)
    args = [*sm.states, *sm.params]
    mass = sp.lambdify(args, sm.mass, modules="numpy", cse=True)
    forcing = sp.lambdify(args, sm.forcing, modules="numpy", cse=True)

    def rhs(t, x):
        a = (*x, *p)
        return np.linalg.solve(np.asarray(mass(*a), dtype=float), np.asarray(forcing(*a), float).ravel())

    t_eval = np.linspace(t_end - 5.0, t_end, 5001)
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, t_end), x0, method="Radau", t_eval=t_eval, rtol=rtol, atol=atol)
    dt = time.perf_counter() - t0
    iy = [i for i, s in enumerate(sm.states) if s.name in ("psi", "delta")]
    amps = [0.5 * np.ptp(sol.y[i]) for i in iy]
    return dt, amps[0], amps[1], sol.status


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="coulomb9")
    ap.add_argument("--velocity", type=float, default=50.0)
    ap.add_argument("--fz", type=float, default=1.5e5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--skip-naive", action="store_true")
    a = ap.parse_args()
    m = nlgshimmy.load(a.model)
    p = m.param_vector(V=a.velocity, Fz=a.fz)
    ref = simulate(m, p, SimulationOptions(method="bdf", reltol=1e-10, abstol=1e-12, max_steps=10**7))
    ref_m = ref.metrics()
    print(f"{a.model} at V={a.velocity:g} m/s, Fz={a.fz:g} N, 30 s: reference {ref_m.classification}, "
          f"psi_amp={ref_m.psi_amp:.6g} rad, delta_amp={ref_m.delta_amp:.6g} rad")
    best = {}
    configs = [("adams", 1e-5, 1e-7), ("adams", 1e-6, 1e-8), ("adams", 1e-7, 1e-9), ("adams", 1e-8, 1e-10),
               ("adams", 1e-9, 1e-11), ("bdf", 1e-5, 1e-7), ("bdf", 1e-6, 1e-8), ("bdf", 1e-7, 1e-9)]
    for method, rtol, atol in configs:
        opts = SimulationOptions(method=method, reltol=rtol, abstol=atol)
        times = []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            r = simulate(m, p, opts)
            times.append(time.perf_counter() - t0)
        err = _amp_error(r.metrics(), ref_m)
        print(f"  cvodes {method:5s} rtol={rtol:g} atol={atol:g}: {min(times) * 1e3:7.1f} ms "
              f"(min of {a.repeat}), amplitude error {err:.1e}")
        best[(method, rtol)] = (min(times), err)
    t_fast, e_fast = best[("adams", 1e-6)]
    if a.skip_naive:
        print(f"HEADLINE {a.model} 30 s run: {t_fast * 1e3:.1f} ms (adams, rtol 1e-6, amplitude error "
              f"{e_fast:.1e}); naive path skipped")
        return
    x0 = initial_state(m, p)
    dt, ap_, ad_, st = naive_run(a.model, p, x0, 30.0, 1e-6, 1e-8)
    e_naive = max(abs(ap_ / ref_m.psi_amp - 1), abs(ad_ / ref_m.delta_amp - 1))
    print(f"  naive lambdify + Radau rtol=1e-6 atol=1e-8: {dt * 1e3:9.1f} ms, amplitude error "
          f"{e_naive:.1e} (solve_ivp status {st})")
    equal = [(t, k) for k, (t, e) in best.items() if e <= e_naive]
    t_eq, k_eq = min(equal) if equal else (min(best.values())[0], None)
    eq_text = (f"at equal accuracy ({k_eq[0]} rtol {k_eq[1]:g}: {t_eq * 1e3:.0f} ms) {dt / t_eq:.0f}x"
               if k_eq else "no CVODES setting reached the naive accuracy")
    print(f"HEADLINE {a.model} 30 s run: {t_fast * 1e3:.1f} ms per run on one core (cvodes adams rtol 1e-6, "
          f"amp. error {e_fast:.1e}); naive {dt:.2f} s (error {e_naive:.1e}); ratio {dt / t_fast:.0f}x, "
          f"{eq_text}")


if __name__ == "__main__":
    main()
