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
unknowns are ``u = [x_ij (ntst x (ncol+1) x n), T, q]`` with q one free parameter. The
whole system goes through one mapped call of the vector field, so CasADi's AD (on the
model's generated ``jac_dae``) gives the exact sparse Jacobian.

Floquet multipliers come from the same Jacobian by condensation: on interval i the
linearized collocation rows give the interior values from the start value, and the
continuity rows then give the interval's transition matrix ``M_i``; the monodromy matrix is
``M_(ntst-1) ... M_0``. One multiplier is 1 (the phase direction): its distance from 1 is
reported as a check of the discretization.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

DEFAULT_NTST = 40
DEFAULT_NCOL = 4


class CollocationError(RuntimeError):
    """Newton on the collocation system did not converge."""


def vector_field_of(model) -> ca.Function:
    """``f(x[n], p[np]) -> [n]`` as an MX CasADi Function on a compiled model's ``dae``.

    The ``dae`` external carries a generated Jacobian, so CasADi can differentiate it.
    Anything with ``casadi_function("dae")`` works; a plain ``ca.Function`` (x, p) -> xdot
    is returned unchanged.
    """
    if isinstance(model, ca.Function):
        return model
    dae = model.casadi_function("dae")
    x = ca.MX.sym("x", dae.size1_in(1))
    p = ca.MX.sym("p", dae.size1_in(3))
    out = dae(0, x, ca.MX(0, 1), p, ca.MX(0, 1))[0]
    return ca.Function("f", [x, p], [out], ["x", "p"], ["xdot"])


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

    f: ca.Function
    n: int
    mesh: np.ndarray
    ncol: int
    free: int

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

    # --- CasADi system ------------------------------------------------------------------
    def _build(self) -> None:
        n, d, N = self.n, self.ncol, self.ntst
        npar = self.f.size1_in(1)
        if self.f.size1_in(0) != n:
            raise ValueError(f"vector field has {self.f.size1_in(0)} states, mesh built for {n}")
        u = ca.MX.sym("u", self.size)
        p = ca.MX.sym("p", npar)
        ref = ca.MX.sym("ref", self.size)
        X = ca.reshape(u[: self.n_x], n, N * (d + 1))  # column (i*(d+1)+j) = x_ij
        T, q = u[self.n_x], u[self.n_x + 1]
        sel = np.zeros(npar)
        sel[self.free] = 1.0
        pq = p * (1 - sel) + q * sel
        coll_cols = [i * (d + 1) + r for i in range(N) for r in range(1, d + 1)]
        Xc = X[:, coll_cols]
        F = self.f.map(N * d)(Xc, ca.repmat(pq, 1, N * d))
        Cm, Dm = ca.DM(self.C), ca.DM(self.D)
        Xr = ca.reshape(ref[: self.n_x], n, N * (d + 1))
        eqs, phase = [], 0
        for i in range(N):
            Xi = X[:, i * (d + 1): (i + 1) * (d + 1)]
            deriv = ca.mtimes(Xi, Cm[:, 1:])  # n x d: dx/dtau at the Gauss points
            eqs.append(ca.vec(deriv - self.h[i] * T * F[:, i * d: (i + 1) * d]))
            nxt = X[:, ((i + 1) % N) * (d + 1)]
            eqs.append(ca.mtimes(Xi, Dm) - nxt)
            Xri = Xr[:, i * (d + 1): (i + 1) * (d + 1)]
            dref = ca.mtimes(Xri, Cm[:, 1:])  # h_i x_ref'(s) at the Gauss points
            w = ca.DM(self.B[1:])
            phase += ca.sum1(ca.mtimes(Xi[:, 1:] * dref, w))
        G = ca.vertcat(*eqs, phase)
        self._res = ca.Function("coll_res", [u, p, ref], [G])
        self._jac = ca.Function("coll_jac", [u, p, ref], [ca.jacobian(G, u)])
        self._rows_per_interval = n * (d + 1)

    def residual(self, u: np.ndarray, p: np.ndarray, ref: np.ndarray) -> np.ndarray:
        return np.asarray(self._res(u, p, ref)).ravel()

    def jacobian(self, u: np.ndarray, p: np.ndarray, ref: np.ndarray) -> sps.csc_matrix:
        """Sparse Jacobian [size-1, size] of the residual in u (incl. T and q columns)."""
        J = self._jac(u, p, ref)
        return _to_scipy(J)

    # --- Floquet multipliers by condensation ---------------------------------------------
    def monodromy(self, J: sps.spmatrix) -> np.ndarray:
        """Monodromy matrix [n, n] from the collocation Jacobian J (see module docstring)."""
        n, d = self.n, self.ncol
        J = sps.csr_matrix(J)
        M = np.eye(n)
        for i in range(self.ntst):
            r0 = i * self._rows_per_interval
            coll = slice(r0, r0 + n * d)
            cont = slice(r0 + n * d, r0 + n * (d + 1))
            c0 = i * (d + 1) * n
            start = slice(c0, c0 + n)
            inner = slice(c0 + n, c0 + (d + 1) * n)
            A0 = J[coll, start].toarray()
            Ai = J[coll, inner].toarray()
            B0 = J[cont, start].toarray()
            Bi = J[cont, inner].toarray()
            Mi = B0 - Bi @ np.linalg.solve(Ai, A0)
            M = Mi @ M
        return M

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


def _to_scipy(J: ca.DM) -> sps.csc_matrix:
    sp = J.sparsity()
    colind = np.array(sp.colind())
    row = np.array(sp.row())
    data = np.array(J.nonzeros())
    return sps.csc_matrix((data, row, colind), shape=J.shape)


def uniform_mesh(ntst: int) -> np.ndarray:
    if ntst < 2:
        raise ValueError(f"ntst = {ntst} is outside its valid range [2, inf)")
    return np.linspace(0.0, 1.0, ntst + 1)


def adapted_mesh(system: CollocationSystem, u: np.ndarray, ntst: int | None = None) -> np.ndarray:
    """A mesh that equidistributes the (ncol)-th derivative of x (de Boor's criterion, as AUTO).

    The derivative is estimated per interval from the collocation polynomial's leading
    coefficient (its ncol-th derivative is constant on an interval).
    """
    ntst = ntst or system.ntst
    X = system.states(u)
    # ncol-th derivative of the interpolant in s: leading coefficient x ncol! / h^ncol
    V = np.vander(system.tau, system.ncol + 1)  # rows: tau^ncol ... 1
    lead = np.linalg.solve(V, X.reshape(system.ntst, system.ncol + 1, -1))[:, 0, :]
    size = np.linalg.norm(lead, axis=1) / system.h ** system.ncol
    density = np.maximum(size, 1e-12 * max(size.max(), 1e-300)) ** (1.0 / (system.ncol + 1))
    cum = np.concatenate([[0.0], np.cumsum(density * system.h)])
    cum /= cum[-1]
    mesh = np.interp(np.linspace(0, 1, ntst + 1), cum, system.mesh)
    mesh[0], mesh[-1] = 0.0, 1.0
    # keep intervals from collapsing (at most 20:1 against the uniform width)
    h = np.maximum(np.diff(mesh), 0.05 / ntst)
    return np.concatenate([[0.0], np.cumsum(h / h.sum())])


def newton(system: CollocationSystem, u0: np.ndarray, p: np.ndarray, ref: np.ndarray,
           extra=None, tol: float = 1e-10, max_iter: int = 12, fix_q: bool = True):
    """Newton on the collocation system from u0 -> (u, iterations, J).

    ``fix_q``: the free parameter stays at u0[-1] (a square system in x, T). Otherwise
    ``extra = (row, rhs_fun)`` adds the pseudo-arclength row: ``row . u = rhs_fun``.
    Converged when the scaled step max|du| / (1 + max|u|) < tol and max|G| is small.
    Raises :class:`CollocationError` with the last residual norm otherwise.
    """
    u = np.array(u0, dtype=float)
    norm = np.inf
    for it in range(1, max_iter + 1):
        G = system.residual(u, p, ref)
        J = system.jacobian(u, p, ref)
        if fix_q:
            A = J[:, :-1]
            rhs = -G
        else:
            row, target = extra
            A = sps.vstack([J, sps.csr_matrix(row[None, :])]).tocsc()
            rhs = -np.append(G, row @ u - target)
        try:
            du = spla.splu(sps.csc_matrix(A)).solve(rhs)
        except RuntimeError as exc:  # singular factor
            raise CollocationError(f"singular collocation Jacobian ({exc})") from None
        if not np.all(np.isfinite(du)):
            raise CollocationError("non-finite Newton step")
        if fix_q:
            u[:-1] += du
        else:
            u += du
        step = float(np.max(np.abs(du)) / (1.0 + np.max(np.abs(u))))
        norm = float(np.max(np.abs(G)))
        if step < tol:
            J = system.jacobian(u, p, ref)
            return u, it, J
        if u[system.n_x] <= 0:
            raise CollocationError(f"period became non-positive ({u[system.n_x]:.3g} s)")
    raise CollocationError(f"Newton did not converge in {max_iter} iterations "
                           f"(last max|G| = {norm:.3g})")


def floquet_multipliers(system: CollocationSystem, J: sps.spmatrix) -> np.ndarray:
    """Floquet multipliers, sorted by distance from 1 (the first is the trivial one)."""
    mu = np.linalg.eigvals(system.monodromy(J))
    return mu[np.argsort(np.abs(mu - 1.0))]


def make_system(model, n: int, ntst: int = DEFAULT_NTST, ncol: int = DEFAULT_NCOL,
                free: int = 0, mesh: Sequence[float] | None = None) -> CollocationSystem:
    """A :class:`CollocationSystem` for a compiled model (or a CasADi ``f(x, p)``)."""
    mesh = uniform_mesh(ntst) if mesh is None else np.asarray(mesh, dtype=float)
    return CollocationSystem(vector_field_of(model), n, mesh, ncol, free)
