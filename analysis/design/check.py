"""Nonlinear check of a design: the optimum run through the shimmy map (``plan_map``/``run_map``).

The design's parameters are simulated on a small (V, Fz) grid spanning the envelope with
the nonlinear model (``linear5`` designs are checked with ``nonlinear5``, whose linearization
differs from eq. 27: docs/model.md; other models with themselves). A point passes if its
class is in ``NO_SHIMMY`` ("stable" or "decaying").

What the map can and cannot see: each point starts from one initial torsion psi0 (the
paper's protocol, default 0.02 rad; give several with ``psi0``). A stable limit cycle that
coexists with the stable equilibrium (a subcritical onset) is found only if psi0 lies in
its basin; a larger disturbance than the largest psi0 tried can still start shimmy there.
Points between grid nodes are not simulated.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..nonlinear.metrics import NO_SHIMMY

CHECK_MODEL = {"linear5": "nonlinear5"}


@dataclass
class NonlinearCheck:
    model: str
    V: list[float]
    Fz: list[float]
    psi0: list[float]
    counts: dict[str, dict[str, int]]  # per psi0 (as text): class -> number of points
    shimmy_points: list[dict]  # V, Fz, psi0, class of every point with shimmy

    @property
    def passed(self) -> bool:
        return not self.shimmy_points

    def as_dict(self) -> dict:
        return {"model": self.model, "V": self.V, "Fz": self.Fz, "psi0": self.psi0,
                "counts": self.counts, "shimmy_points": self.shimmy_points, "passed": self.passed}

    def text(self) -> str:
        n = len(self.V) * len(self.Fz)
        head = (f"nonlinear check ({self.model}, {len(self.V)} x {len(self.Fz)} map over the envelope, "
                f"psi0 = {', '.join(f'{p:g}' for p in self.psi0)} rad): ")
        if self.passed:
            return head + f"no shimmy at any of the {n * len(self.psi0)} runs"
        return head + f"SHIMMY at {len(self.shimmy_points)} run(s): " + "; ".join(
            f"V={s['V']:.4g}, Fz={s['Fz']:.4g}, psi0={s['psi0']:g}: {s['class']}"
            for s in self.shimmy_points[:8])


def nonlinear_check(problem, d: np.ndarray, n_v: int = 4, n_fz: int = 4, psi0: Sequence[float] = (0.02,),
                    model_name: str | None = None, sim=None, workers: int = 1,
                    progress: bool = False) -> NonlinearCheck:
    """Simulate design ``d`` on an n_v x n_fz grid of the envelope (see module doc)."""
    import nlgshimmy

    from ..nonlinear.maps import plan_map, run_map
    from ..nonlinear.simulate import SimulationOptions

    name = model_name or CHECK_MODEL.get(problem.model.name, problem.model.name)
    model = nlgshimmy.load(name)
    env = problem.envelope
    V = np.linspace(env.v_lo, env.v_hi, n_v) if env.v_hi > env.v_lo else np.array([env.v_lo])
    top = env.fz_hi  # a load curve: grid points above Fz_max(V) are outside and not judged
    lo = max(env.fz_lo, 1e-3 * top)  # Fz = 0 has no static stroke in the 9th-order models
    F = np.linspace(lo, top, n_fz) if top > lo else np.array([top])
    p = problem.params(d)
    overrides = {n: float(p[problem.index(n)]) for n in problem.model.param_names
                 if n in model.param_names and n not in ("V", "Fz")}
    pset = model.default_parameters()
    base = sim or SimulationOptions()
    counts, shimmy = {}, []
    for a in psi0:
        plan = plan_map(model, V, F, pset=pset, overrides=overrides, sim=replace(base, psi0=float(a)))
        res = run_map(plan, None, workers=workers, progress=progress)
        counts[f"{a:g}"] = res.counts()
        labels = res.labels()
        for i, v in enumerate(V):
            for j, f in enumerate(F):
                if env.contains(v, f) and labels[i, j] not in NO_SHIMMY:
                    shimmy.append({"V": float(v), "Fz": float(f), "psi0": float(a),
                                   "class": str(labels[i, j])})
    return NonlinearCheck(name, V.tolist(), F.tolist(), [float(a) for a in psi0], counts, shimmy)
