"""Folds of cycles (LPC) continued in two parameters: the edges of the bistable regions.

A fold of cycles is a cycle where the collocation matrix in (x, T), A = G_(x,T), is
singular (the branch turns in the first parameter). The extended system in
U = (x nodes, T, p1, p2) is

    G(x, T, p1, p2) = 0       collocation, continuity, phase   [N + 1]
    g(x, T, p1, p2) = 0       [A b; c^T 0] [v; g] = [0; 1]     [1]

(the bordered test function of Govaerts; b, c approximate the left and right null vectors
of A and are renewed at every accepted point, which leaves the zero set unchanged). Its
gradient is ``-w^T d(A v)/dU`` with [A^T c; b^T 0] [w; g] = [0; 1]; the directional second
derivative d(A v)/dU is a central difference of the exact sparse Jacobian along v (two
Jacobian evaluations; the only difference quotient of the subpackage, since no generated
second derivative of the collocation system exists). The curve is continued by the
pseudo-arclength loop of :mod:`.continuation` both ways from a fold located on a cycle
branch.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from . import continuation as cont
from .cycle_result import CycleBranch, SpecialPoint
from .cycles import CycleError, CycleProblem, CycleSettings


class FoldSystem:
    """The LPC extended system of a :class:`CycleProblem` with second parameter ``second``."""

    def __init__(self, problem: CycleProblem, second: str, u_fold: np.ndarray):
        names = list(problem.model.param_names)
        if second not in names or second == problem.free:
            raise ValueError(f"second parameter {second!r} must be a parameter of "
                             f"{problem.model.name} other than {problem.free!r}; its parameters "
                             f"are {names}")
        self.problem = problem
        self.second = second
        self.i2 = names.index(second)
        problem.set_reference(u_fold)
        A = self._matrix(u_fold, problem.p)
        self.c = _null_vector(A)
        self.b = _null_vector(A.T.tocsc())

    def _split(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.problem.p.copy()
        p[self.i2] = U[-1]
        return np.asarray(U[:-1], dtype=float), p

    def _matrix(self, u: np.ndarray, p: np.ndarray) -> sps.csc_matrix:
        return self.problem.system.jacobian(u, p, self.problem.ref)[:, :-1].tocsc()  # (x, T)

    def _bordered(self, A: sps.csc_matrix):
        M = sps.bmat([[A, sps.csc_matrix(self.b[:, None])],
                      [sps.csr_matrix(self.c[None, :]), None]], format="csc")
        lu = spla.splu(M)
        rhs = np.zeros(M.shape[0])
        rhs[-1] = 1.0
        vg = lu.solve(rhs)
        wg = lu.solve(rhs, trans="T")
        return vg[:-1], wg[:-1], float(vg[-1])

    def residual(self, U: np.ndarray) -> np.ndarray:
        u, p = self._split(U)
        G = self.problem.system.residual(u, p, self.problem.ref)
        return np.append(G, self._bordered(self._matrix(u, p))[2])

    def jacobian(self, U: np.ndarray):
        u, p = self._split(U)
        sysm, ref = self.problem.system, self.problem.ref
        J = sysm.jacobian(u, p, ref)
        col2 = sysm.param_column(u, p, self.i2)
        v, w, _ = self._bordered(J[:, :-1].tocsc())
        vt = np.append(v, 0.0)  # the direction in u (q unchanged)
        h = 1e-6 * max(np.max(np.abs(u[:sysm.n_x])), 1e-12) / max(np.max(np.abs(v[:sysm.n_x])), 1e-300)
        Jp, Jm = sysm.jacobian(u + h * vt, p, ref), sysm.jacobian(u - h * vt, p, ref)
        grad_u = -((Jp - Jm).T @ w) / (2 * h)
        grad_2 = -float(w @ (sysm.param_column(u + h * vt, p, self.i2)
                             - sysm.param_column(u - h * vt, p, self.i2))) / (2 * h)
        top = sps.hstack([J, sps.csc_matrix(col2[:, None])])
        return sps.vstack([top, sps.csr_matrix(np.append(grad_u, grad_2)[None, :])]).tocsc()

    def renew_borders(self, U: np.ndarray) -> None:
        """Reference cycle and borders b, c moved to the accepted point U."""
        u, p = self._split(U)
        self.problem.set_reference(u)
        v, w, _ = self._bordered(self._matrix(u, p))
        self.c = v / np.linalg.norm(v)
        self.b = w / np.linalg.norm(w)


def _null_vector(A: sps.csc_matrix, steps: int = 3) -> np.ndarray:
    """Approximate null vector of a nearly singular sparse A by inverse iteration."""
    try:
        lu = spla.splu(A)
    except RuntimeError:  # exactly singular: shift slightly
        lu = spla.splu((A + 1e-12 * abs(A).max() * sps.identity(A.shape[0])).tocsc())
    x = np.random.default_rng(1).standard_normal(A.shape[0])
    for _ in range(steps):
        x = lu.solve(x)
        x /= np.linalg.norm(x)
    return x


@dataclass
class FoldCurve:
    """A continued curve of folds of cycles (SI units; arrays over the m points)."""

    model: str
    model_hash: str
    first: str
    second: str
    first_values: np.ndarray
    second_values: np.ndarray
    period: np.ndarray
    amplitudes: np.ndarray  # [m, n]
    state_names: list[str]
    status: tuple[str, str]  # the two ends
    messages: tuple[str, str] = ("", "")
    params: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.first_values)

    @property
    def failed(self) -> bool:
        return any(s in cont.FAILED for s in self.status)

    def save(self, path: str | Path) -> Path:
        """CSV of the points plus ``<path>.json`` with the model hash, parameters, ends."""
        path = Path(path)
        cols = [self.first_values, self.second_values, self.period, *self.amplitudes.T]
        header = ",".join([self.first, self.second, "period [s]",
                           *[f"amp_{n}" for n in self.state_names]])
        np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="",
                   fmt="%.12g")
        meta = {"model": self.model, "model_hash": self.model_hash, "first": self.first,
                "second": self.second, "state_names": self.state_names,
                "status": list(self.status), "messages": list(self.messages),
                "params": self.params}
        path.with_suffix(path.suffix + ".json").write_text(json.dumps(meta, indent=1))
        return path

    def plot(self, path: str | Path | None = None):
        from ..figures.bifurcation_figures import plot_fold_curves

        return plot_fold_curves([self], path)

    @classmethod
    def load(cls, path: str | Path) -> FoldCurve:
        path = Path(path)
        meta = json.loads(path.with_suffix(path.suffix + ".json").read_text())
        data = np.atleast_2d(np.loadtxt(path, delimiter=",", skiprows=1))
        return cls(meta["model"], meta["model_hash"], meta["first"], meta["second"], data[:, 0],
                   data[:, 1], data[:, 2], data[:, 3:], meta["state_names"],
                   tuple(meta["status"]), tuple(meta["messages"]), meta["params"])


def fold_curve(model, branch: CycleBranch, fold: SpecialPoint, second: str,
               second_range: tuple[float, float], first_range: tuple[float, float] | None = None,
               settings: CycleSettings | None = None, max_steps: int = 60,
               progress: bool | str = False, tol: float | None = None) -> FoldCurve:
    """Continue the fold of cycles ``fold`` of ``branch`` in (branch.free, ``second``).

    The curve is followed both ways until it leaves the box (``first_range`` x
    ``second_range`` [SI]), fails (status and last good point), or ends after ``max_steps``;
    ``tol``: the corrector's max|r| (default ``settings.tol``; the fold system's Jacobian
    holds a difference quotient, so Newton converges only linearly below ~1e-9).
    """
    if fold.kind != "LPC" or fold.u is None:
        raise CycleError("fold_curve needs a located LPC point of a branch computed in this "
                         "session (its cycle is not stored in files)")
    mesh = fold.mesh if fold.mesh is not None else branch.mesh_of(fold.index)
    settings = settings or CycleSettings(ntst=len(mesh) - 1, ncol=branch.ncol)
    p = np.array([branch.params[n] for n in model.param_names])
    problem = CycleProblem(model, p, branch.free, settings, mesh=mesh)
    fs = FoldSystem(problem, second, fold.u)
    i2 = model.param_names.index(second)
    U0 = np.append(fold.u, p[i2])
    amp = problem.amplitudes(fold.u)
    amp = np.maximum(amp, 1e-2 * max(amp.max(), 1e-12))  # as for cycle branches (cycles.py)
    scale = np.append(problem.scale(fold.u, amp), max(np.ptp(second_range), 1e-12) / 20)
    if first_range is not None:
        scale[-2] = max(np.ptp(first_range), 1e-12) / 20
    lo = np.full(U0.size, -np.inf)
    hi = np.full(U0.size, np.inf)
    lo[-1], hi[-1] = second_range
    if first_range is not None:
        lo[-2], hi[-2] = first_range
    cs = cont.ContinuationSettings(h0=0.05, h_min=1e-5, h_max=0.5, max_steps=max_steps,
                                   tol=settings.tol if tol is None else tol)
    ends = []
    for sign in (1.0, -1.0):
        fs.renew_borders(U0)
        direction = np.zeros(U0.size)
        direction[-1] = sign
        br = cont.continue_branch(fs.residual, fs.jacobian, U0, direction=direction, settings=cs,
                                  scale=scale, lower=lo, upper=hi, on_point=fs.renew_borders,
                                  progress=f"fold curve {'up' if sign > 0 else 'down'}"
                                  if progress else False)
        ends.append(br)
    pts = np.concatenate([ends[1].points[::-1], ends[0].points[1:]])
    n_x = problem.system.n_x
    amps = np.array([problem.amplitudes(P[:-1]) for P in pts])
    return FoldCurve(model.name, model.hash, branch.free, second, pts[:, -2].copy(),
                     pts[:, -1].copy(), pts[:, n_x].copy(), amps, problem.state_names,
                     (ends[1].status, ends[0].status), (ends[1].message, ends[0].message),
                     dict(zip(model.param_names, map(float, p), strict=True)))
