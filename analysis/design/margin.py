"""Margin values q (<= 0: met) of every eigenvalue at one point, and their exact gradients.

``point_margins`` evaluates, at parameter vector p, the margin q_k of every eigenvalue of
J = f_x(x*(p), p) not in an excluded mode, sorted by decreasing q (slot 0 is the worst), and
d q_k / d p_names from the eigenvalue sensitivities of :mod:`..linear.sensitivity`:
d lambda_k/dp = u_k^T (f_xp + f_xx[dx*/dp]) v_k (generated second derivatives, including the
equilibrium shift), never finite differences.

Why every slot, not only the critical eigenvalue: sorted margins are continuous in p, and
constraining all slots q_(0) <= 0, q_(1) <= 0, ... is the same feasible set as q_(0) <= 0
alone, but near a swap of modes (torsional and lateral trading places) the linearization of
the slot constraints carries both modes' gradients, which a single "critical eigenvalue"
gradient does not (it jumps at the swap).

``margin_stack`` is the batched, gradient-free version for the envelope search.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..linear.eigen import (
    jacobian_stack,
    modal_analysis,
    mode_inertias,
    mode_label,
    sorted_eig,
    sorted_eigvals,
)
from ..linear.equilibrium import equilibrium_stack
from ..linear.sensitivity import total_jacobian_derivative


class Counter:
    """Deterministic work counts of a design run (eigen-decompositions, line searches)."""

    def __init__(self) -> None:
        self.eig = 0  # eigen-decompositions of J (one per evaluated point)
        self.lines = 0  # per-V searches along Fz of the envelope search
        self.gradients = 0  # margin gradient evaluations (points)

    def as_dict(self) -> dict[str, int]:
        return {"eigen_decompositions": self.eig, "fz_line_searches": self.lines,
                "gradient_points": self.gradients}


@dataclass
class PointMargins:
    """Margins at one point: q [k] sorted decreasing, dq [k, n_names], eigenvalues, labels."""

    q: np.ndarray
    dq: np.ndarray | None
    eigenvalues: np.ndarray
    modes: list[str]


def point_margins(model, margin, p: np.ndarray, names: Sequence[str] | None = None,
                  exclude_modes: Sequence[str] = (), counter: Counter | None = None) -> PointMargins:
    """Sorted margins at p and (if ``names``) their gradients d q / d p_names.

    Raises :class:`EquilibriumError` where the model has no equilibrium.
    """
    p = np.asarray(p, dtype=float)
    ma = modal_analysis(model, p)
    x, lam, V, U, labels = ma.x, ma.eigenvalues, ma.right, ma.left, ma.labels
    if counter is not None:
        counter.eig += 1
    keep = np.array([lab not in exclude_modes for lab in labels], bool)
    q = margin.q(lam)
    dq = None
    if names is not None:
        cols = [model.param_names.index(n) for n in names]
        dJ = total_jacobian_derivative(model, x, p)[:, :, cols]
        dlam = np.einsum("ki,ijm,jk->km", U, dJ, V)
        dq = margin.dq(lam, dlam)
        if counter is not None:
            counter.gradients += 1
    order = np.argsort(-q[keep], kind="stable")
    idx = np.flatnonzero(keep)[order]
    return PointMargins(q[idx], None if dq is None else dq[idx], lam[idx], [labels[i] for i in idx])


def margin_stack(model, margin, P: np.ndarray, exclude_modes: Sequence[str] = (),
                 counter: Counter | None = None) -> np.ndarray:
    """Worst margin max_k q_k at each row of P [m, np] -> [m] (NaN: no equilibrium there)."""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    out = np.full(len(P), np.nan)
    X = equilibrium_stack(model, P, failed="nan")
    ok = np.all(np.isfinite(X), axis=1)
    if not ok.any():
        return out
    J = jacobian_stack(model, X[ok], P[ok])
    good = np.all(np.isfinite(J), axis=(1, 2))
    rows = np.flatnonzero(ok)[good]
    if counter is not None:
        counter.eig += int(good.sum())
    if not exclude_modes:
        out[rows] = margin.q(sorted_eigvals(J[good])).max(axis=-1)
        return out
    lam, V, _ = sorted_eig(J[good])
    q = margin.q(lam)
    for r, row in enumerate(rows):
        inert = mode_inertias(model, P[row])
        keep = [mode_label(V[r, :, k], model.state_names, inert) not in exclude_modes
                for k in range(lam.shape[1])]
        out[row] = q[r][keep].max() if any(keep) else -np.inf
    return out

