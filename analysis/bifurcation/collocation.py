"""Periodic orbits by orthogonal collocation, written in CasADi (exact sparse Jacobian).

A cycle of ``x' = f(x, p)`` with unknown period T is sought as ``dx/ds = T f(x, p)`` on
s in [0, 1]. The interval is cut into ``ntst`` mesh intervals; on each one x(s) is the
polynomial of degree ``ncol`` through its start value and its values at the ``ncol``
Gauss-Legendre points (CasADi's ``collocation_points``). Equations, per interval i:

* collocation at the Gauss points r = 1..ncol: ``sum_j C[j, r] x_ij = h_i T f(x_ir, p)``;
* continuity: ``sum_j D[j] x_ij = x_(i+1)0``, closed periodically (the last interval's end
  is the first start);

plus the integral phase condition ``int_0^1 <x(s), x_ref'(s)> ds = 0`` against a reference
cycle (Gauss quadrature, exact for the polynomials), which fixes the time shift. The
unknowns are ``u = [x_ij (ntst x (ncol+1) x n), T, q]`` with q one free parameter.

The residual takes one mapped CasADi call of the generated ``f``; the exact sparse
Jacobian is assembled from one mapped call each of the generated ``f_x`` and ``f_p`` into a
sparsity pattern fixed at construction (measured: CasADi AD of the same system written
in MX through the ``dae`` external's ``jac_dae`` costs ~32 ms per Jacobian on
``nonlinear5`` at ntst = 40, ncol = 4, the assembly ~1 ms).

Floquet multipliers come from the same blocks by condensation: on interval i the
linearized collocation rows give the interior values from the start value, and the
continuity rows then give the interval's transition matrix ``M_i``; the monodromy matrix is
``M_(ntst-1) ... M_0``. One multiplier is 1 (the phase direction): its distance from 1 is
reported as a check of the discretization.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sps

DEFAULT_NTST = 40
DEFAULT_NCOL = 4


class VectorField:
    """f(x, p) and its Jacobians f_x, f_p evaluated at many points in one mapped call each.

    From a compiled model: its generated ``f``, ``f_x`` and ``f_p`` (exact derivatives).
    From a plain CasADi ``f(x[n], p[np]) -> [n]`` (e.g. a normal form in a test): the
    Jacobians by CasADi AD of it.
    """

    def __init__(self, model):
        if isinstance(model, ca.Function):
            x = ca.SX.sym("x", model.size1_in(0))
            p = ca.SX.sym("p", model.size1_in(1))
            y = model(x, p)
            self._f = ca.Function("f", [x, p], [y])
            self._fx = ca.Function("f_x", [x, p], [ca.densify(ca.jacobian(y, x))])
            self._fp = ca.Function("f_p", [x, p], [ca.densify(ca.jacobian(y, p))])
        else:
            self._f = model.casadi_function("f")
            self._fx = model.casadi_function("f_x")
            self._fp = model.casadi_function("f_p")
        self.n = self._f.size1_in(0)
        self.n_params = self._f.size1_in(1)
        self._maps: dict = {}

    def _mapped(self, fun: ca.Function, m: int):
        """``fun`` over m points (p shared by all), through its buffer: a fresh flat output,
        column-major, i.e. point by point."""
        from ..compiled import BufferedCall

        key = (fun.name(), m)
        if key not in self._maps:
            if fun.nnz_out(0) != fun.numel_out(0):
                raise ValueError(f"{fun.name()}: a sparse output cannot be read as a dense array")
            call = BufferedCall(fun.map(m, [False, True], [False]))
            self._maps[key] = lambda *inputs, call=call: call(*inputs).copy()
        return self._maps[key]

    def values(self, X: np.ndarray, p: np.ndarray) -> np.ndarray:
        """f at the points X [m, n] -> [m, n]."""
        m, n = X.shape
        return self._mapped(self._f, m)(X, p).reshape(m, n)

    def jac_x(self, X: np.ndarray, p: np.ndarray) -> np.ndarray:
        """f_x at the points X [m, n] -> [m, n, n]."""
        m, n = X.shape
        # column-major n x (n m): point k's column j is the run [(k n + j) n, ... + n)
        return self._mapped(self._fx, m)(X, p).reshape(m, n, n).transpose(0, 2, 1)

    def jac_p(self, X: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
        """d f / d p_k at the points X [m, n] -> [m, n]."""
        m, n = X.shape
        return self._mapped(self._fp, m)(X, p).reshape(m, self.n_params, n)[:, k, :]


def _lagrange_tables(ncol: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(tau [ncol+1], C [ncol+1, ncol+1] derivative, D [ncol+1] end value, B [ncol+1] weights)."""
    tau = np.append(0.0, ca.collocation_points(ncol, "legendre"))
    C = np.zeros((ncol + 1, ncol + 1))
    D = np.zeros(ncol + 1)
    B = np.zeros(ncol + 1)
    for j in range(ncol + 1):
        poly = np.poly1d([1.0])
        for r in range(ncol + 1):
            if r != j:
                poly *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = poly(1.0)
        dpoly = np.polyder(poly)
        C[j] = [dpoly(t) for t in tau]
        ipoly = np.polyint(poly)
        B[j] = ipoly(1.0) - ipoly(0.0)
    return tau, C, D, B


@dataclass
class CollocationSystem:
    """The collocation equations of one vector field on one mesh, as compiled CasADi calls.

    ``mesh``: breakpoints 0 = s_0 < ... < s_ntst = 1; ``free``: index of the free parameter
    in p. Call :meth:`residual` / :meth:`jacobian` with u, the full parameter vector ``p``
    (its ``free`` entry is replaced by u[-1]) and the phase reference ``ref`` (a previous u).
    """

    f: object  # a compiled model or a CasADi f(x, p) (see VectorField)
    n: int
    mesh: np.ndarray
    ncol: int
    free: int
    field: VectorField | None = None  # shared by the systems of one model on other meshes

    def __post_init__(self) -> None:
        self.mesh = np.asarray(self.mesh, dtype=float)
        if self.mesh.ndim != 1 or len(self.mesh) < 3 or self.mesh[0] != 0 or self.mesh[-1] != 1 \
                or np.any(np.diff(self.mesh) <= 0):
            raise ValueError("collocation mesh must increase strictly from 0 to 1 "
                             f"with >= 2 intervals, got {self.mesh!r}")
        if not 1 <= self.ncol <= 7:
            raise ValueError(f"ncol = {self.ncol} is outside its valid range [1, 7]")
        self.ntst = len(self.mesh) - 1
        self.tau, self.C, self.D, self.B = _lagrange_tables(self.ncol)
        self.h = np.diff(self.mesh)
        # d^ncol/dt^ncol of the Lagrange basis (constant) and the interpolation-error constant
        # max_t |prod_j (t - tau_j)| / (ncol+1)! on [0, 1]
        self._lead = np.array([math.factorial(self.ncol) / np.prod(self.tau[j] - np.delete(self.tau, j))
                               for j in range(self.ncol + 1)])
        t = np.linspace(0.0, 1.0, 2001)
        self._err_const = float(np.max(np.abs(np.prod(t[:, None] - self.tau[None, :], axis=1)))
                                / math.factorial(self.ncol + 1))
        self.n_x = self.ntst * (self.ncol + 1) * self.n
        self.size = self.n_x + 2
        self._build()

    # --- layout -----------------------------------------------------------------------
    def states(self, u: np.ndarray) -> np.ndarray:
        """x values [ntst, ncol+1, n] of u."""
        return np.asarray(u[: self.n_x]).reshape(self.ntst, self.ncol + 1, self.n)

    def times(self) -> np.ndarray:
        """s of every node [ntst, ncol+1] (interval starts and Gauss points)."""
        return self.mesh[:-1, None] + self.h[:, None] * self.tau[None, :]

    def pack(self, X: np.ndarray, T: float, q: float) -> np.ndarray:
        return np.concatenate([np.asarray(X, dtype=float).ravel(), [T, q]])

    # --- the equations ------------------------------------------------------------------
    def _build(self) -> None:
        n, d, N = self.n, self.ncol, self.ntst
        if self.field is None:
            self.field = VectorField(self.f)
        if self.field.n != n:
            raise ValueError(f"vector field has {self.field.n} states, mesh built for {n}")
        col = np.arange(self.n_x).reshape(N, d + 1, n)
        row_coll = np.arange(self.n_x).reshape(N, d + 1, n)[:, :d, :]  # [i, r-1, k]
        row_cont = np.arange(self.n_x).reshape(N, d + 1, n)[:, d, :]  # [i, k]
        k_idx = np.arange(n)
        rows, cols, self._const = [], [], []
        # collocation rows: C[j, r] on the diagonal of every node j ...
        for j in range(d + 1):
            for r in range(1, d + 1):
                rows.append(row_coll[:, r - 1, :].ravel())
                cols.append(col[:, j, :].ravel())
                self._const.append(np.full(N * n, self.C[j, r]))
        # continuity rows: D[j] x_ij - x_(i+1)0
        for j in range(d + 1):
            rows.append(row_cont.ravel())
            cols.append(col[:, j, :].ravel())
            self._const.append(np.full(N * n, self.D[j]))
        rows.append(row_cont.ravel())
        cols.append(col[(np.arange(N) + 1) % N, 0, :].ravel())
        self._const.append(np.full(N * n, -1.0))
        # ... minus h T f_x(x_ir) blocks, the T and q columns, the phase row
        blk_r = row_coll[:, :, :, None] + 0 * k_idx[None, None, None, :]  # [i, r, k, k']
        blk_c = col[:, 1:, None, :] + 0 * k_idx[None, None, :, None]
        rows += [blk_r.ravel(), row_coll.ravel(), row_coll.ravel(), np.full(N * d * n, self.n_x)]
        cols += [blk_c.ravel(), np.full(N * d * n, self.n_x), np.full(N * d * n, self.n_x + 1),
                 col[:, 1:, :].ravel()]
        self._rows = np.concatenate(rows)
        self._cols = np.concatenate(cols)
        self._const = np.concatenate(self._const)

    def _pieces(self, u: np.ndarray, p: np.ndarray):
        X = self.states(u)
        T, q = float(u[self.n_x]), float(u[self.n_x + 1])
        pq = np.array(p, dtype=float)
        pq[self.free] = q
        Xc = X[:, 1:, :].reshape(-1, self.n)
        return X, T, pq, Xc

    def _phase_weights(self, ref: np.ndarray) -> np.ndarray:
        """B_r x_ref'(tau_r) h_i-free weights [ntst, ncol, n] of the phase condition."""
        Xr = self.states(ref)
        dref = np.einsum("jr,ijk->irk", self.C[:, 1:], Xr)
        return self.B[None, 1:, None] * dref

    def residual(self, u: np.ndarray, p: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """G(u) [size-1]: collocation and continuity rows per interval, then the phase."""
        X, T, pq, Xc = self._pieces(u, p)
        N, d, n = self.ntst, self.ncol, self.n
        F = self.field.values(Xc, pq).reshape(N, d, n)
        coll = np.einsum("jr,ijk->irk", self.C[:, 1:], X) - self.h[:, None, None] * T * F
        cont = np.einsum("j,ijk->ik", self.D, X) - X[(np.arange(N) + 1) % N, 0, :]
        phase = float(np.sum(self._phase_weights(ref) * X[:, 1:, :]))
        return np.append(np.concatenate([coll.reshape(N, d * n), cont], axis=1).ravel(), phase)

    def jacobian(self, u: np.ndarray, p: np.ndarray, ref: np.ndarray) -> sps.csc_matrix:
        """Sparse Jacobian [size-1, size] of the residual in u (incl. T and q columns)."""
        X, T, pq, Xc = self._pieces(u, p)
        A = self.field.jac_x(Xc, pq)  # [N d, n, n]
        F = self.field.values(Xc, pq)
        Fq = self.field.jac_p(Xc, pq, self.free)
        hh = np.repeat(self.h, self.ncol)[:, None]
        data = np.concatenate([self._const, (-hh[:, :, None] * T * A).ravel(),
                               (-hh * F).ravel(), (-hh * T * Fq).ravel(),
                               self._phase_weights(ref).ravel()])
        return sps.csc_matrix((data, (self._rows, self._cols)), shape=(self.n_x + 1, self.size))

    def bordered_solve(self, J, row: np.ndarray, rhs: np.ndarray, trans: bool = False) -> np.ndarray:
        """Solve [J; row^T] z = rhs (or its transpose) for a Jacobian J of these equations with
        k globals and k - 1 dense rows (columns possibly scaled) by condensation
        (:mod:`.condensation`; the sparse LU where that fails). LinAlgError if singular."""
        from .condensation import bordered_solve

        return bordered_solve(self, J, row, rhs, trans)

    def param_column(self, u: np.ndarray, p: np.ndarray, k: int) -> np.ndarray:
        """dG/dp_k [size-1] for any parameter k (zero in continuity and phase rows)."""
        X, T, pq, Xc = self._pieces(u, p)
        N, d, n = self.ntst, self.ncol, self.n
        Fk = self.field.jac_p(Xc, pq, k).reshape(N, d, n)
        coll = -self.h[:, None, None] * T * Fk
        out = np.concatenate([coll.reshape(N, d * n), np.zeros((N, n))], axis=1).ravel()
        return np.append(out, 0.0)

    # --- Floquet multipliers by condensation ---------------------------------------------
    def monodromy(self, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Monodromy matrix [n, n] of the cycle u by condensation (module docstring)."""
        X, T, pq, Xc = self._pieces(u, p)
        n, d, N = self.n, self.ncol, self.ntst
        A = self.field.jac_x(Xc, pq).reshape(N, d, n, n)
        eye = np.eye(n)
        inner = np.einsum("jr,ab->rajb", self.C[1:, 1:], eye)[None].repeat(N, axis=0)
        for r in range(d):
            inner[:, r, :, r, :] -= self.h[:, None, None] * T * A[:, r]
        inner = inner.reshape(N, d * n, d * n)
        start = np.kron(self.C[0, 1:][:, None], eye)  # d n x n
        Dint = np.kron(self.D[1:][None, :], eye)  # n x d n
        sol = np.linalg.solve(inner, np.broadcast_to(start, (N, d * n, n)))
        Ms = self.D[0] * eye - Dint @ sol
        M = eye
        for Mi in Ms:
            M = Mi @ M
        return M

    # --- meshes and the error estimate ---------------------------------------------------
    def on_mesh(self, mesh: np.ndarray) -> CollocationSystem:
        """The same equations on another mesh (any ntst; the vector field is shared)."""
        return CollocationSystem(self.f, self.n, mesh, self.ncol, self.free, self.field)

    def transfer(self, u: np.ndarray, other: CollocationSystem) -> np.ndarray:
        """u (or a direction in u) on ``other``'s mesh: this system's polynomials evaluated at
        ``other``'s nodes; T and q copied."""
        X = self.evaluate(u, other.times().ravel()).reshape(other.ntst, other.ncol + 1, self.n)
        return other.pack(X, u[self.n_x], u[self.n_x + 1])

    def highest_derivative(self, u: np.ndarray) -> np.ndarray:
        """d^ncol x / ds^ncol [ntst, n] on every interval (constant: degree-ncol polynomials)."""
        X = self.states(u)
        return np.einsum("j,ijk->ik", self._lead, X) / self.h[:, None] ** self.ncol

    def error_density(self, u: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """|d^(ncol+1) x / ds^(ncol+1)| / scale [ntst, n] per interval.

        As in AUTO and COLSYS: the ncol-th derivative is constant on an interval, so the next
        one is estimated from its jumps between neighbouring intervals (divided by the distance
        of their centres; periodic), an interval taking the mean of its two ends.
        """
        Dm = self.highest_derivative(u) / np.asarray(scale, dtype=float)[None, :]
        dist = 0.5 * (self.h + np.roll(self.h, -1))
        jump = np.abs(np.roll(Dm, -1, axis=0) - Dm) / dist[:, None]  # at the end of interval i
        return 0.5 * (jump + np.roll(jump, 1, axis=0))

    def error_estimate(self, u: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """Estimated largest error of x(s) on every interval [ntst], in units of ``scale`` [n]:
        c h^(ncol+1) max_k |x_k^(ncol+1)| / scale_k (c: the interpolation-error constant of
        the ncol+1 nodes)."""
        dens = self.error_density(u, scale).max(axis=1)
        return self._err_const * self.h ** (self.ncol + 1) * dens

    def equidistribute(self, u: np.ndarray, scale: np.ndarray, tol: float | None = None,
                       ntst: int | None = None, floor: float = 0.05,
                       ntst_range: tuple[int, int] = (4, 10_000)) -> tuple[np.ndarray, float]:
        """A new mesh that equidistributes the error estimate of u, and its predicted error.

        The density rho = (max_k |x_k^(ncol+1)| / scale_k)^(1/(ncol+1)) (plus ``floor`` times
        its mean, so that no part of the orbit is left without points) is piecewise constant;
        the new breakpoints cut its integral I into equal parts, so every interval's error is
        c (I / ntst)^(ncol+1). ``ntst`` fixes the number of intervals; otherwise, with ``tol``,
        the smallest ntst in ``ntst_range`` whose predicted error is <= tol (the current ntst
        without either). Returns (mesh [ntst+1], predicted error in units of ``scale``).
        """
        m1 = self.ncol + 1
        rho = self.error_density(u, scale).max(axis=1) ** (1.0 / m1)
        rho = rho + floor * float(np.sum(rho * self.h)) + 1e-300
        F = np.concatenate([[0.0], np.cumsum(rho * self.h)])
        if ntst is None:
            ntst = self.ntst if tol is None else math.ceil(F[-1] * (self._err_const / tol) ** (1.0 / m1))
            ntst = int(min(max(ntst, ntst_range[0]), ntst_range[1]))
        mesh = np.interp(np.linspace(0.0, F[-1], ntst + 1), F, self.mesh)
        mesh[0], mesh[-1] = 0.0, 1.0
        return mesh, self._err_const * (F[-1] / ntst) ** m1

    # --- interpolation ------------------------------------------------------------------
    def evaluate(self, u: np.ndarray, s: np.ndarray) -> np.ndarray:
        """x(s) [len(s), n] of the collocation polynomials of u at s in [0, 1]."""
        X = self.states(u)
        s = np.mod(np.asarray(s, dtype=float), 1.0)
        i = np.clip(np.searchsorted(self.mesh, s, side="right") - 1, 0, self.ntst - 1)
        tl = (s - self.mesh[i]) / self.h[i]
        basis = np.ones((len(s), self.ncol + 1))
        for j in range(self.ncol + 1):
            for r in range(self.ncol + 1):
                if r != j:
                    basis[:, j] *= (tl - self.tau[r]) / (self.tau[j] - self.tau[r])
        return np.einsum("kj,kjn->kn", basis, X[i])

    def from_samples(self, t: np.ndarray, x: np.ndarray, period: float) -> np.ndarray:
        """Node values [ntst, ncol+1, n] interpolated from samples t [k] (one period), x [k, n]."""
        s_nodes = self.times().ravel()
        s = (np.asarray(t) - t[0]) / period
        cols = [np.interp(s_nodes, s, x[:, k], period=1.0) for k in range(self.n)]
        return np.stack(cols, axis=-1).reshape(self.ntst, self.ncol + 1, self.n)

    def l2_weights(self) -> np.ndarray:
        """Quadrature weights [ntst, ncol+1] of int_0^1 (.) ds on the nodes (0 at starts)."""
        return self.h[:, None] * self.B[None, :]


def uniform_mesh(ntst: int) -> np.ndarray:
    if ntst < 2:
        raise ValueError(f"ntst = {ntst} is outside its valid range [2, inf)")
    return np.linspace(0.0, 1.0, ntst + 1)


def floquet_multipliers(system: CollocationSystem, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Floquet multipliers, sorted by distance from 1 (the first is the trivial one)."""
    mu = np.linalg.eigvals(system.monodromy(u, p))
    return mu[np.argsort(np.abs(mu - 1.0))]


def make_system(model, n: int, ntst: int = DEFAULT_NTST, ncol: int = DEFAULT_NCOL,
                free: int = 0, mesh: Sequence[float] | None = None) -> CollocationSystem:
    """A :class:`CollocationSystem` for a compiled model (or a CasADi ``f(x, p)``)."""
    mesh = uniform_mesh(ntst) if mesh is None else np.asarray(mesh, dtype=float)
    return CollocationSystem(model, n, mesh, ncol, free)
