"""Post-optimal sensitivity: how the optimum objective moves with a fixed parameter.

At an optimum with active margin constraints q_j(d*, p) = 0, stationarity reads
w + sum_j mu_j grad_d q_j - nu_lo + nu_hi = 0 with mu, nu >= 0 (nu: design variables at a
bound). The multipliers are found by non-negative least squares from the exact gradients,
and the envelope theorem gives d f*/d p_k = sum_j mu_j d q_j / d p_k for every fixed parameter
p_k (the active points move too, but q is stationary there, so to first order they do not
count). With one design variable and one active point this is the implicit-function result
d d*/d p = -(d q/d p) / (d q/d d) times the weight.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import nnls

from .margin import point_margins


def optimum_sensitivity(problem, design: dict[str, float], active: Sequence[dict], names: Sequence[str],
                        tol: float = 1e-6) -> dict:
    """{"multipliers": [...], "d_objective": {name: d f*/d p}, "residual": stationarity residual}.

    ``active``: the result's worst points (dicts with V, Fz and any overrides); those with
    |q| <= ``tol`` are the active constraints.
    """
    d = np.array([design[n] for n in problem.names])
    pts = [{k: v for k, v in w.items() if k in problem.model.param_names} for w in active
           if abs(w.get("q", np.inf)) <= tol]
    G, Q = [], []
    for pt in pts:
        pm = point_margins(problem.model, problem.margin, problem.params(d, pt),
                           [*problem.names, *names], problem.exclude_modes)
        G.append(pm.dq[0, :len(problem.names)])
        Q.append(pm.dq[0, len(problem.names):])
    w = problem.weight_vector
    span = problem.upper - problem.lower
    at_lo = np.flatnonzero(d <= problem.lower + 1e-9 * span)
    at_hi = np.flatnonzero(d >= problem.upper - 1e-9 * span)
    cols = [np.asarray(g) for g in G]
    cols += [-np.eye(len(d))[i] for i in at_lo] + [np.eye(len(d))[i] for i in at_hi]
    if not cols:
        return {"multipliers": [], "d_objective": dict.fromkeys(names, 0.0),
                "residual": float(np.linalg.norm(w))}
    A = np.column_stack(cols)
    scale = np.linalg.norm(A, axis=0)
    z, res = nnls(A / scale, -w)
    z /= scale
    mu = z[:len(G)]
    df = np.sum(mu[:, None] * np.array(Q), axis=0) if G else np.zeros(len(names))
    return {"multipliers": mu.tolist(), "points": pts,
            "d_objective": dict(zip(names, df.tolist(), strict=True)),
            "residual": float(res / max(np.linalg.norm(w), 1e-300))}
