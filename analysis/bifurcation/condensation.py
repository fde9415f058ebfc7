"""Bordered collocation systems solved by condensation, as AUTO does.

A collocation Jacobian J (:class:`.collocation.CollocationSystem`) has, per mesh interval i,
ncol n collocation rows that touch only that interval's nodes and the k global columns
(period, parameters), n continuity rows that also touch the next interval's start, and
below the interval rows k - 1 dense rows (the phase condition, a fold's test-function
gradient); a bordered system adds one more dense row. Unknowns: per interval its start
x0_i (n) and its Gauss-point values (ncol n), then the k globals.

:class:`CondensedLU` eliminates every interval's Gauss-point unknowns with a dense LU of its
collocation block Ci (ncol n square), which leaves the Schur complement S in the mesh-point
values and the globals: a cyclic block-bidiagonal system (N n + k unknowns) bordered by the
dense rows, factored by a sparse LU with pivoting (no single-shooting recursion through the
intervals, which would be unstable for strongly damped or unstable modes). It solves with
the matrix and with its transpose (S^T is the transposed system's Schur complement), the
same solutions as a sparse LU of the whole matrix to rounding, at a fraction of its cost
(nonlinear9 at ntst 40, 2202 unknowns: 4-8 ms a solve against 11-19 ms).

Every solve checks its residual on the whole system; a pattern that is not the collocation
one, a singular interval block or a residual above :data:`CONDENSED_RTOL` makes
:func:`bordered_solve` use the sparse LU of the whole matrix instead (counted in
:data:`CONDENSATION_FALLBACKS`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

#: a condensed solve whose residual exceeds this times |M| |z| + |rhs| in some row (an
#: ill-conditioned interval block) is redone by the sparse LU of the whole matrix
CONDENSED_RTOL = 1e-8
#: why bordered solves went to the sparse LU instead of the condensation (reason -> count;
#: for diagnostics and tests)
CONDENSATION_FALLBACKS: dict[str, int] = {}
#: Jacobian patterns whose entry -> block maps are kept per collocation system
PATTERNS_KEPT = 4


class NotCondensable(Exception):
    """The matrix cannot be condensed (its reason is the message)."""


def block_index(N: int, ncol: int, n: int, J) -> np.ndarray | None:
    """Where each stored entry of the CSR matrix J [nx + k - 1, nx + k] (nx = N (ncol+1) n)
    goes in the flat concatenation of L [N, b, b] (interval i's rows and nodes, b = (ncol+1)
    n), E [N, n, n] (its continuity rows at the next start), G [N, b, k] (its rows at the
    globals) and the k - 1 dense rows [k - 1, nx + k]; None if J has an entry outside that
    pattern."""
    b, dn = (ncol + 1) * n, ncol * n
    nx = N * b
    k = J.shape[1] - nx
    r = np.repeat(np.arange(J.shape[0]), np.diff(J.indptr))
    c = J.indices.astype(np.int64)
    ri, rl, ci, cl = r // b, r % b, c // b, c % b
    block = r < nx
    own = block & (c < nx) & (ci == ri)
    nxt = block & (c < nx) & (ci == (ri + 1) % N) & (cl < n) & (rl >= dn)
    glob = block & (c >= nx)
    dense = ~block
    dest = np.full(r.size, -1, dtype=np.int64)
    o_e = N * b * b
    o_g = o_e + N * n * n
    o_r = o_g + N * b * k
    dest[own] = (ri[own] * b + rl[own]) * b + cl[own]
    dest[nxt] = o_e + (ri[nxt] * n + rl[nxt] - dn) * n + cl[nxt]
    dest[glob] = o_g + (ri[glob] * b + rl[glob]) * k + c[glob] - nx
    dest[dense] = o_r + (r[dense] - nx) * (nx + k) + c[dense]
    return None if np.any(dest < 0) else dest


class CondensedLU:
    """The factorization of M = [J; row^T] by condensation (module docstring); ``solve(rhs)``
    and ``solve(rhs, trans=True)`` (M^T). NotCondensable if J's pattern is not the
    collocation one or an interval block is singular; LinAlgError if S is singular."""

    def __init__(self, N: int, ncol: int, n: int, J, row: np.ndarray, dest: np.ndarray):
        self.N, self.ncol, self.n = N, ncol, n
        b, dn = (ncol + 1) * n, ncol * n
        nx = N * b
        self.b, self.dn, self.nx = b, dn, nx
        k = self.k = J.shape[1] - nx
        self.J, self.row = J, np.asarray(row, dtype=float)
        sizes = np.cumsum([0, N * b * b, N * n * n, N * b * k, (k - 1) * (nx + k)])
        buf = np.bincount(dest, weights=J.data, minlength=sizes[-1])
        L = buf[:sizes[1]].reshape(N, b, b)
        E = buf[sizes[1]:sizes[2]].reshape(N, n, n)
        G = buf[sizes[2]:sizes[3]].reshape(N, b, k)
        R = np.vstack([buf[sizes[3]:].reshape(k - 1, nx + k), self.row])  # the k dense rows
        self.Ci, self.Cb, self.Gc = L[:, :dn, n:], L[:, :dn, :n], G[:, :dn, :]
        self.Di = L[:, dn:, n:]
        Rx = R[:, :nx].reshape(k, N, b)
        self.Rint = Rx[:, :, n:]  # [k, N, dn]
        try:  # Ci^{-1} [Cb | Gc]: the Gauss-point values in terms of the start and globals
            Z = np.linalg.solve(self.Ci, np.concatenate([self.Cb, self.Gc], axis=2))
        except np.linalg.LinAlgError:
            raise NotCondensable("singular interval block") from None
        self.Zx, self.Zg = Z[:, :, :n], Z[:, :, n:]
        A = L[:, dn:, :n] - self.Di @ self.Zx  # [N, n, n]
        Gr = G[:, dn:, :] - self.Di @ self.Zg  # [N, n, k]
        Rr0 = Rx[:, :, :n] - np.einsum("kia,iab->kib", self.Rint, self.Zx)  # [k, N, n]
        Rrg = R[:, nx:] - np.einsum("kia,iag->kg", self.Rint, self.Zg)  # [k, k]
        # S in (x0_0 .. x0_{N-1}, globals): row block i holds A_i at x0_i, E_i at x0_{i+1}
        # (cyclic) and Gr_i at the globals; then the k dense rows
        m = N * n
        i, a, c = np.meshgrid(np.arange(N), np.arange(n), np.arange(n), indexing="ij")
        ig, ag, g = np.meshgrid(np.arange(N), np.arange(n), np.arange(k), indexing="ij")
        rows = np.concatenate([(i * n + a).ravel(), (i * n + a).ravel(), (ig * n + ag).ravel(),
                               np.repeat(m + np.arange(k), m + k)])
        cols = np.concatenate([(i * n + c).ravel(), ((i + 1) % N * n + c).ravel(),
                               (m + g).ravel(), np.tile(np.arange(m + k), k)])
        vals = np.concatenate([A.ravel(), E.ravel(), Gr.ravel(),
                               np.concatenate([Rr0.reshape(k, m), Rrg], axis=1).ravel()])
        S = sps.csc_matrix((vals, (rows, cols)), shape=(m + k, m + k))
        try:
            # minimum degree on S^T + S: the least fill of SuperLU's orderings here
            self.lu = spla.splu(S, permc_spec="MMD_AT_PLUS_A")
        except RuntimeError:  # "Factor is exactly singular"
            raise np.linalg.LinAlgError("singular bordered matrix") from None

    def solve(self, rhs: np.ndarray, trans: bool = False) -> np.ndarray:
        """M z = rhs (or M^T z = rhs); NotCondensable if the residual check fails."""
        rhs = np.asarray(rhs, dtype=float)
        J, row = self.J, self.row
        if trans:
            z = self._transposed(rhs)
            res = J.T @ z[:-1] + row * z[-1] - rhs
            size = abs(J).T @ np.abs(z[:-1]) + np.abs(row) * abs(z[-1])
        else:
            z = self._forward(rhs)
            res = np.append(J @ z, row @ z) - rhs
            size = np.append(abs(J) @ np.abs(z), np.abs(row) @ np.abs(z))
        if not np.all(np.abs(res) <= CONDENSED_RTOL * (size + np.abs(rhs)) + 1e-300):
            raise NotCondensable("residual above CONDENSED_RTOL")
        return z

    def _forward(self, rhs: np.ndarray) -> np.ndarray:
        N, n, b, dn, nx = self.N, self.n, self.b, self.dn, self.nx
        rb = rhs[:nx].reshape(N, b)
        Zr = np.linalg.solve(self.Ci, rb[:, :dn, None])[:, :, 0]
        rr = rb[:, dn:] - np.einsum("iab,ib->ia", self.Di, Zr)
        rR = rhs[nx:] - np.einsum("kia,ia->k", self.Rint, Zr)
        y = self.lu.solve(np.concatenate([rr.ravel(), rR]))
        x0, g = y[:N * n].reshape(N, n), y[N * n:]
        xint = Zr - np.einsum("iab,ib->ia", self.Zx, x0) - self.Zg @ g
        return np.concatenate([np.concatenate([x0, xint], axis=1).ravel(), g])

    def _transposed(self, rhs: np.ndarray) -> np.ndarray:
        """M^T w = rhs: w_c = Ci^{-T} (r_I - M_oI^T w_o), S^T w_o = r_K - M_cK^T Ci^{-T} r_I."""
        N, n, b, nx = self.N, self.n, self.b, self.nx
        CiT = self.Ci.transpose(0, 2, 1)
        rb = rhs[:nx].reshape(N, b)
        rI, rx0, rg = rb[:, n:], rb[:, :n], rhs[nx:]
        Y = np.linalg.solve(CiT, rI[:, :, None])[:, :, 0]
        rKx = rx0 - np.einsum("iab,ia->ib", self.Cb, Y)
        rKg = rg - np.einsum("iag,ia->g", self.Gc, Y)
        wo = self.lu.solve(np.concatenate([rKx.ravel(), rKg]), trans="T")
        wcont, wdense = wo[:N * n].reshape(N, n), wo[N * n:]
        t = rI - np.einsum("iab,ia->ib", self.Di, wcont) - np.einsum("kia,k->ia", self.Rint, wdense)
        wc = np.linalg.solve(CiT, t[:, :, None])[:, :, 0]
        return np.concatenate([np.concatenate([wc, wcont], axis=1).ravel(), wdense])


def _fallback(reason: str) -> None:
    CONDENSATION_FALLBACKS[reason] = CONDENSATION_FALLBACKS.get(reason, 0) + 1


def factor(sysm, J, row: np.ndarray) -> CondensedLU | None:
    """The condensed factorization of [J; row^T] for the collocation system ``sysm`` (its
    Jacobian with k globals and k - 1 dense rows, columns possibly scaled), or None (counted)
    where J cannot be condensed."""
    J = J.tocsr()
    k = J.shape[1] - sysm.n_x
    if k < 1 or J.shape[0] != sysm.n_x + k - 1:
        _fallback("not the collocation pattern")
        return None
    key = hash((J.shape, J.indptr.tobytes(), J.indices.tobytes()))
    cache = sysm.__dict__.setdefault("_patterns", {})
    if key not in cache:
        if len(cache) >= PATTERNS_KEPT:
            cache.pop(next(iter(cache)))
        cache[key] = block_index(sysm.ntst, sysm.ncol, sysm.n, J)
    dest = cache[key]
    if dest is None:
        _fallback("not the collocation pattern")
        return None
    try:
        return CondensedLU(sysm.ntst, sysm.ncol, sysm.n, J, row, dest)
    except NotCondensable as exc:
        _fallback(str(exc))
        return None


def solver(sysm, J, row: np.ndarray):
    """``solve(rhs, trans=False)`` for [J; row^T] (its transpose with ``trans``): by one
    condensed factorization, or where that fails by one sparse LU of the whole matrix
    (module docstring). LinAlgError if singular."""
    from .continuation import bordered_matrix

    lu = factor(sysm, J, row)
    whole = []

    def solve(rhs: np.ndarray, trans: bool = False) -> np.ndarray:
        if lu is not None:
            try:
                return lu.solve(rhs, trans)
            except NotCondensable as exc:
                _fallback(str(exc))
        if not whole:
            try:
                whole.append(spla.splu(bordered_matrix(J, row), permc_spec="MMD_AT_PLUS_A"))
            except RuntimeError:  # "Factor is exactly singular"
                raise np.linalg.LinAlgError("singular bordered matrix") from None
        z = whole[0].solve(np.asarray(rhs, dtype=float), trans="T" if trans else "N")
        if not np.all(np.isfinite(z)):
            raise np.linalg.LinAlgError("singular bordered matrix")
        return z

    return solve


def bordered_solve(sysm, J, row: np.ndarray, rhs: np.ndarray, trans: bool = False) -> np.ndarray:
    """Solve [J; row^T] z = rhs (its transpose with ``trans``): :func:`solver` for one
    right-hand side."""
    return solver(sysm, J, row)(rhs, trans)
