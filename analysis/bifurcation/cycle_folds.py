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
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from . import continuation as cont
from .cycle_result import CycleBranch, SpecialPoint
from .cycles import CycleError, CycleProblem, CycleSettings

#: meshes tried for a fold curve's point whose equidistributed mesh misses mesh_tol
REMESH_TRIES = 3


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
        """(v, w, g) of [A b; c^T 0]: its columns x, T and b are a collocation Jacobian with
        two globals, solved with its transpose by one condensed factorization."""
        from .condensation import solver

        solve = solver(self.problem.system, sps.hstack([A, sps.csc_matrix(self.b[:, None])]),
                       np.append(self.c, 0.0))
        rhs = np.zeros(A.shape[0] + 1)
        rhs[-1] = 1.0
        vg = solve(rhs)
        wg = solve(rhs, trans=True)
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
        M = sps.vstack([top, sps.csr_matrix(np.append(grad_u, grad_2)[None, :])]).tocsr()
        return cont.StructuredJacobian(M, sysm.bordered_solve)  # globals T, q, p2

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
    mesh_error: np.ndarray | None = None  # [m] each point's error estimate on its mesh
    ntst: np.ndarray | None = None  # [m] its mesh's intervals

    @property
    def max_mesh_error(self) -> float:
        """The largest error estimate of the curve's cycles (units of their amplitudes; NaN
        if not recorded)."""
        if self.mesh_error is None or not len(self.mesh_error):
            return float("nan")
        return float(np.max(self.mesh_error))

    def __len__(self) -> int:
        return len(self.first_values)

    @property
    def failed(self) -> bool:
        return any(s in cont.FAILED for s in self.status)

    def save(self, path: str | Path) -> Path:
        """CSV of the points plus ``<path>.json`` with the model hash, parameters, ends."""
        path = Path(path)
        cols = [self.first_values, self.second_values, self.period, *self.amplitudes.T]
        header = [self.first, self.second, "period [s]", *[f"amp_{n}" for n in self.state_names]]
        if self.mesh_error is not None:
            cols += [self.mesh_error, self.ntst]
            header += ["mesh_error", "ntst"]
        header = ",".join(header)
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
        n = len(meta["state_names"])
        mesh = data.shape[1] >= 5 + n  # written with the points' mesh errors
        return cls(meta["model"], meta["model_hash"], meta["first"], meta["second"], data[:, 0],
                   data[:, 1], data[:, 2], data[:, 3:3 + n], meta["state_names"],
                   tuple(meta["status"]), tuple(meta["messages"]), meta["params"],
                   data[:, 3 + n] if mesh else None, data[:, 4 + n].astype(int) if mesh else None)


def fold_curve(model, branch: CycleBranch, fold: SpecialPoint, second: str,
               second_range: tuple[float, float], first_range: tuple[float, float] | None = None,
               settings: CycleSettings | None = None, max_steps: int = 60,
               progress: bool | str = False, tol: float | None = None) -> FoldCurve:
    """Continue the fold of cycles ``fold`` of ``branch`` in (branch.free, ``second``).

    The curve is followed both ways until it leaves the box (``first_range`` x
    ``second_range`` [SI]), fails (status and last good point), or ends after ``max_steps``;
    ``tol``: the corrector's max|r| (default ``settings.tol``; the fold system's Jacobian
    holds a difference quotient, so Newton converges only linearly below ~1e-9). The mesh
    adapts along the curve as on a cycle branch: a point whose error estimate exceeds
    ``settings.mesh_tol`` ends a piece, and the curve goes on from it on an equidistributed
    mesh (ntst up to ``settings.ntst_max``); every point's estimate is in ``mesh_error``.
    """
    if fold.kind != "LPC" or fold.u is None:
        raise CycleError("fold_curve needs a located LPC point of a branch computed in this "
                         "session (its cycle is not stored in files)")
    mesh = fold.mesh if fold.mesh is not None else branch.mesh_of(fold.index)
    settings = settings or CycleSettings(ntst=len(mesh) - 1, ncol=branch.ncol)
    p = np.array([branch.params[n] for n in model.param_names])
    problem = CycleProblem(model, p, branch.free, settings, mesh=mesh)
    start_system = problem.system
    i2 = model.param_names.index(second)
    U0 = np.append(fold.u, p[i2])
    amp = problem.amplitudes(fold.u)
    problem.state_scale = np.maximum(amp, 1e-2 * max(amp.max(), 1e-12))  # as for cycle branches
    cs = cont.ContinuationSettings(h0=0.05, h_min=1e-5, h_max=0.5, max_steps=max_steps,
                                   tol=settings.tol if tol is None else tol)
    ends = []
    for sign in (1.0, -1.0):
        problem.use_system(start_system)
        direction = np.zeros(U0.size)
        direction[-1] = sign
        label = f"fold curve {'up' if sign > 0 else 'down'}" if progress else False
        ends.append(_adaptive_fold_direction(problem, second, U0, direction, cs, second_range,
                                             first_range, label))
    (rec1, st1, msg1), (rec0, st0, msg0) = ends[1], ends[0]
    rec = {k: np.concatenate([rec1[k][::-1], rec0[k][1:]]) for k in rec0}
    return FoldCurve(model.name, model.hash, branch.free, second, rec["first"], rec["second"],
                     rec["period"], rec["amplitudes"], problem.state_names, (st1, st0), (msg1, msg0),
                     dict(zip(model.param_names, map(float, p), strict=True)), rec["mesh_error"],
                     rec["ntst"].astype(int))


def _adaptive_fold_direction(problem: CycleProblem, second: str, U: np.ndarray,
                             direction: np.ndarray, cs, second_range, first_range, progress):
    """One direction of a fold curve from U (cycle unknowns and the second parameter), in
    pieces on the meshes the error estimate asks for (:meth:`CycleProblem.proposed_mesh`).
    Returns (the points' record: first, second, period, amplitudes, mesh_error, ntst; the
    end status and message)."""
    from dataclasses import replace

    from .cycles import REMESH

    keys = ("first", "second", "period", "amplitudes", "mesh_error", "ntst")
    rec: dict[str, list] = {k: [] for k in keys}
    steps, d, h = cs.max_steps, direction, cs.h0
    mesh = problem.proposed_mesh(U[:-1])  # the fold's cycle on a mesh that meets mesh_tol
    if mesh is not None:
        U, d = _remeshed_start(problem, second, U, d, mesh, cs)
    while True:
        sysm = problem.system
        fs = FoldSystem(problem, second, U[:-1])
        proposal: dict = {}

        def stop(V, proposal=proposal):
            mesh = problem.proposed_mesh(V[:-1])
            if mesh is not None:
                proposal["mesh"] = mesh
                return REMESH
            return None

        scale = np.append(problem.scale(U[:-1], problem.state_scale),
                          max(np.ptp(second_range), 1e-12) / 20)
        lo, hi = np.full(U.size, -np.inf), np.full(U.size, np.inf)
        lo[-1], hi[-1] = second_range
        if first_range is not None:
            scale[-2] = max(np.ptp(first_range), 1e-12) / 20
            lo[-2], hi[-2] = first_range
        fs.renew_borders(U)
        br = cont.continue_branch(fs.residual, fs.jacobian, U, direction=d,
                                  settings=replace(cs, max_steps=steps, h0=min(max(h, cs.h_min), cs.h_max)),
                                  scale=scale, lower=lo, upper=hi, on_point=fs.renew_borders,
                                  stop=stop, progress=progress)
        if rec["first"]:  # the previous piece's last point, now this piece's first on its mesh
            for k in keys:
                rec[k].pop()
        for P in br.points:
            u = P[:-1]
            rec["first"].append(P[-2])
            rec["second"].append(P[-1])
            rec["period"].append(P[sysm.n_x])
            rec["amplitudes"].append(problem.amplitudes(u))
            rec["mesh_error"].append(problem.mesh_error(u))
            rec["ntst"].append(sysm.ntst)
        steps -= len(br) - 1
        remesh = br.status == "stopped" and br.message == REMESH
        if not remesh or steps <= 0 or len(br) < 2:
            status, message = br.status, br.message
            if remesh:  # out of steps, or a new mesh that did not hold for one step
                status, message = ("max_steps", "") if steps <= 0 else (
                    "stopped", "the mesh error estimate exceeds mesh_tol again right after a new mesh")
            return {k: np.array(v) for k, v in rec.items()}, status, message
        U, d = _remeshed_start(problem, second, br.points[-1], br.tangents[-1] * br.scale,
                               proposal["mesh"], cs)
        h = br.h


def _remeshed_start(problem: CycleProblem, second: str, U: np.ndarray, d: np.ndarray,
                    mesh: np.ndarray, cs, tries: int = REMESH_TRIES):
    """U (cycle unknowns and the second parameter) and the direction d moved to ``mesh`` and
    corrected onto the fold there; where the corrected fold still misses ``mesh_tol`` (the
    equidistribution's predicted error is not reached), moved again to an equidistributed
    mesh of 1.5x the intervals, up to ``tries`` meshes. An uncorrected point is left to the
    continuation's own start correction."""
    st = problem.settings
    for _ in range(tries):
        u, du = problem.remesh(U[:-1], mesh, d[:-1])
        U, d = np.append(u, U[-1]), np.append(du, d[-1])
        fs = FoldSystem(problem, second, U[:-1])
        b = d / np.linalg.norm(d)
        res = cont.newton(fs.residual, fs.jacobian, U, cs.tol, 2 * cs.max_iter,
                          border=(b, float(b @ U)))
        if not res.converged:
            return U, d
        U = res.u
        n_next = math.ceil(1.5 * problem.system.ntst)
        if problem.mesh_error(U[:-1]) <= st.mesh_tol or n_next > st.ntst_max:
            return U, d
        mesh, _ = problem.system.equidistribute(U[:-1], problem.error_scale(U[:-1]), ntst=n_next)
    return U, d
