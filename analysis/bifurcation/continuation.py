"""Pseudo-arclength continuation of a solution curve r(u) = 0, r: R^N -> R^(N-1).

Generic: the unknown vector u holds the state-like unknowns *and* the free parameter (one
more unknown than equations), so the same loop continues equilibria, Hopf points in two
parameters, or periodic orbits (collocation unknowns + period + parameter). The caller
gives ``residual(u) -> [N-1]`` and ``jacobian(u) -> [N-1, N]``, a dense array or a
``scipy.sparse`` matrix (kept sparse: bordered systems are solved with ``spsolve``, e.g.
for collocation unknowns).

Algorithm (Keller's pseudo-arclength, as in AUTO/MatCont):

* scaled coordinates w = u / scale (``scale`` [units of u] makes the components
  comparable; the arclength is measured in w);
* tangent t: the unit null vector of the Jacobian, from the bordered system
  [J; t_old^T] t = [0; 1], oriented along t_old;
* predictor w_pred = w + h t; corrector: Newton on the bordered system
  r(w) = 0, t^T (w - w_pred) = 0;
* step control: h grows by ``grow`` after an easy corrector (<= ``easy_iterations``),
  shrinks by ``shrink`` after a failed one and the step is retried; when h falls below
  ``h_min`` the branch **ends** with status ``"step_too_small"`` and its last good point
  (never a silent gap).

End statuses (``Branch.status``): ``"max_steps"``, ``"bounds"`` (left the box
``lower``/``upper``; the last point inside is kept), ``"stopped"`` (the ``stop`` callback
said so), ``"closed"`` (returned to the start: a closed curve), ``"step_too_small"``,
``"singular"`` (bordered matrix singular at the start), ``"start_failed"`` (the start point
did not converge). Monitors (test functions) are evaluated at every point; their sign
changes are reported as :class:`Event` brackets and can be located with
:func:`locate_event`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

Residual = Callable[[np.ndarray], np.ndarray]
Jacobian = Callable[[np.ndarray], np.ndarray]

#: statuses that mean the branch ended because a computation failed (not a normal end)
FAILED = ("step_too_small", "singular", "start_failed")


class ContinuationError(RuntimeError):
    """Bad continuation input (not a failed step: those end the branch with a status)."""


def _issparse(J) -> bool:
    return hasattr(J, "tocsc")  # scipy.sparse matrices and arrays (and StructuredJacobian)


@dataclass
class StructuredJacobian:
    """A sparse Jacobian with a solver that knows its structure: ``solve(matrix, row, rhs)``
    solves [matrix; row^T] z = rhs (e.g. :meth:`.collocation.CollocationSystem.bordered_solve`
    by condensation). What a ``jacobian(u)`` callback may return instead of the bare matrix;
    column scaling keeps the solver."""

    matrix: object
    solve: Callable

    @property
    def shape(self) -> tuple[int, int]:
        return self.matrix.shape

    def tocsc(self):
        return self.matrix.tocsc()

    def toarray(self) -> np.ndarray:
        return self.matrix.toarray()

    def __getitem__(self, key):
        """A slice of the matrix (plain sparse: a slice has another structure)."""
        return self.matrix[key]


def _as_jacobian(J):
    """A dense float array, or a scipy.sparse matrix kept sparse (CSR)."""
    if isinstance(J, StructuredJacobian):
        return StructuredJacobian(_as_jacobian(J.matrix), J.solve)
    return J.tocsr().astype(float, copy=False) if _issparse(J) else np.asarray(J, dtype=float)


def _finite(J) -> bool:
    if isinstance(J, StructuredJacobian):
        J = J.matrix
    return bool(np.all(np.isfinite(J.data if _issparse(J) else J)))


def _scale_columns(J, s: np.ndarray):
    """J diag(s) (chain rule dr/dw = dr/du diag(s) for u = w * s)."""
    if isinstance(J, StructuredJacobian):
        return StructuredJacobian(_scale_columns(J.matrix, s), J.solve)
    if _issparse(J):
        J = J.tocsr(copy=True)
        J.data *= s[J.indices]  # column j of every row times s_j
        return J
    return J * s


def sparse_solve(A, rhs: np.ndarray) -> np.ndarray:
    """Solve the square sparse system A z = rhs (SuperLU); LinAlgError if singular."""
    import warnings

    from scipy.sparse.linalg import MatrixRankWarning, spsolve

    with warnings.catch_warnings():
        warnings.simplefilter("error", MatrixRankWarning)
        try:
            # minimum degree on A^T + A: 25 % less time, 35 % less fill than COLAMD on
            # the cyclic block-banded collocation matrices (nonlinear5, ntst = 40)
            z = spsolve(A.tocsc(), rhs, permc_spec="MMD_AT_PLUS_A")
        except MatrixRankWarning:
            raise np.linalg.LinAlgError("singular bordered matrix") from None
    return np.asarray(z, dtype=float)


def bordered_matrix(J, row: np.ndarray):
    """[J; row^T] for a scipy.sparse J (CSC)."""
    from scipy.sparse import csr_matrix, vstack

    return vstack([J, csr_matrix(np.asarray(row, dtype=float)[None, :])]).tocsc()


def sparse_bordered_solve(J, row: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve [J; row^T] z = rhs for a scipy.sparse J; LinAlgError if singular."""
    return sparse_solve(bordered_matrix(J, row), rhs)


def _bordered_solve(J, row: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve [J; row^T] z = rhs (dense, sparse or structured J); LinAlgError if singular."""
    if isinstance(J, StructuredJacobian):
        return J.solve(J.matrix, row, rhs)
    if _issparse(J):
        return sparse_bordered_solve(J, row, rhs)
    return np.linalg.solve(np.vstack([J, row]), rhs)


@dataclass
class NewtonResult:
    u: np.ndarray
    converged: bool
    iterations: int
    residual_norm: float
    message: str = ""


def newton(residual: Residual, jacobian: Jacobian, u0: np.ndarray, tol: float = 1e-10,
           max_iter: int = 12, border: tuple[np.ndarray, float] | None = None,
           scale: np.ndarray | None = None, step_tol: float = 1e-13,
           damped: bool = False) -> NewtonResult:
    """Newton on r(u) = 0 (square), or on [r(u); b^T u - c] = 0 with ``border = (b, c)``.

    ``tol`` bounds max|r| (the residual's own units); the iteration also stops when a
    step is below ``step_tol`` in scaled units (round-off floor). ``scale`` [units of u]
    is used only for that step test. A non-finite residual or a singular matrix ends it
    unconverged with a message. ``damped`` halves a step (up to 20 times) whose residual
    is not finite or not smaller: for starts far from the solution; a continuation
    corrector stays undamped, so that a bad step shrinks h instead.
    """
    u = np.array(u0, dtype=float)
    scale = np.ones_like(u) if scale is None else np.asarray(scale, dtype=float)
    norm = np.inf

    def full_residual(v):
        r = np.asarray(residual(v), dtype=float)
        return np.append(r, border[0] @ v - border[1]) if border is not None else r

    r_next = None
    for it in range(max_iter + 1):
        r = full_residual(u) if r_next is None else r_next
        r_next = None
        if not np.all(np.isfinite(r)):
            return NewtonResult(u, False, it, np.inf, "residual not finite")
        norm = float(np.max(np.abs(r))) if r.size else 0.0
        if norm <= tol:
            return NewtonResult(u, True, it, norm)
        if it == max_iter:
            break
        J = _as_jacobian(jacobian(u))
        try:
            if border is not None:
                du = _bordered_solve(J, border[0], -r)
            elif _issparse(J):
                du = sparse_solve(J, -r)
            else:
                du = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            return NewtonResult(u, False, it, norm, "singular Jacobian")
        if not np.all(np.isfinite(du)):
            return NewtonResult(u, False, it, norm, "singular Jacobian")
        if damped:
            for _ in range(20):
                r_next = full_residual(u + du)
                if np.all(np.isfinite(r_next)) and np.max(np.abs(r_next)) < norm:
                    break
                du = du / 2
            else:
                r_next = None
        u = u + du
        if np.max(np.abs(du / scale)) <= step_tol * (1 + np.max(np.abs(u / scale))):
            r = full_residual(u)
            norm = float(np.max(np.abs(r))) if r.size else 0.0
            ok = bool(np.all(np.isfinite(r))) and norm <= 1e3 * tol
            return NewtonResult(u, ok, it + 1, norm, "" if ok else "stagnated")
    return NewtonResult(u, False, max_iter, norm, f"no convergence in {max_iter} iterations")


@dataclass
class ContinuationSettings:
    """Step control of :func:`continue_branch` (steps h in scaled arclength units)."""

    h0: float = 0.05
    h_min: float = 1e-6
    h_max: float = 0.5
    max_steps: int = 200
    tol: float = 1e-10  # corrector: max|r| in the residual's units
    max_iter: int = 8  # corrector iterations per attempt
    easy_iterations: int = 3  # grow h after a corrector needing at most this many
    grow: float = 1.5
    shrink: float = 0.5

    def check(self) -> None:
        if not 0 < self.h_min <= self.h0 <= self.h_max:
            raise ContinuationError(f"need 0 < h_min <= h0 <= h_max, got h_min={self.h_min:g}, "
                                    f"h0={self.h0:g}, h_max={self.h_max:g}")
        if self.max_steps < 1 or self.max_iter < 1:
            raise ContinuationError("max_steps and max_iter must be >= 1")
        if not (0 < self.shrink < 1 < self.grow):
            raise ContinuationError("need 0 < shrink < 1 < grow")


@dataclass(frozen=True)
class Event:
    """A monitor changed sign between points ``index`` and ``index + 1``."""

    name: str
    index: int


@dataclass
class Branch:
    """A continued curve: points u [m, N] (unscaled), unit tangents (scaled), and its end."""

    points: np.ndarray
    tangents: np.ndarray
    arclength: np.ndarray  # [m], scaled units
    status: str
    message: str = ""
    newton_iterations: list[int] = field(default_factory=list)
    monitors: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    scale: np.ndarray | None = None
    h: float = float("nan")  # the step size the loop would have tried next (scaled units)

    @property
    def last_good(self) -> np.ndarray:
        """The last converged point (the end of the branch, whatever its status)."""
        return self.points[-1]

    @property
    def failed(self) -> bool:
        return self.status in FAILED

    def __len__(self) -> int:
        return len(self.points)


def null_tangent(J, t_ref: np.ndarray | None = None) -> np.ndarray:
    """Unit null vector of J [N-1, N] (dense or scipy.sparse), oriented along ``t_ref``.

    From the bordered system [J; t_ref^T] t = [0; 1]; without a usable ``t_ref`` (none, or
    the bordered matrix is singular) from the SVD of the dense J. A sparse J without
    ``t_ref`` is first bordered with a fixed pseudo-random vector (a dense SVD of a
    collocation Jacobian, 1000-2000 columns, costs seconds).
    """
    if t_ref is None and _issparse(J):
        t = null_tangent(J, np.random.default_rng(0).standard_normal(J.shape[1]))
        return t if t[np.argmax(np.abs(t))] > 0 else -t  # a fixed sign, like the SVD's
    if t_ref is not None:
        try:
            t = _bordered_solve(J, t_ref, np.r_[np.zeros(J.shape[0]), 1.0])
            if np.all(np.isfinite(t)) and np.linalg.norm(t) > 0:
                return t / np.linalg.norm(t)
        except np.linalg.LinAlgError:
            pass
    t = np.linalg.svd(J.toarray() if _issparse(J) else J)[2][-1]
    if t_ref is not None and t @ t_ref < 0:
        t = -t
    return t


def continue_branch(residual: Residual, jacobian: Jacobian, u0: Sequence[float],
                    direction: Sequence[float] | None = None,
                    settings: ContinuationSettings | None = None,
                    scale: Sequence[float] | None = None,
                    lower: Sequence[float] | None = None, upper: Sequence[float] | None = None,
                    monitors: Mapping[str, Callable[[np.ndarray], float]] | None = None,
                    stop: Callable[[np.ndarray], str | None] | None = None,
                    progress: bool | str = False,
                    on_point: Callable[[np.ndarray], None] | None = None,
                    names: Callable[[int], str] | None = None) -> Branch:
    """Continue the solution curve of r(u) = 0 through ``u0`` (see module docstring).

    ``direction`` [units of u] picks the way along the curve (default: the sign that makes
    the last component, usually the parameter, grow). ``lower``/``upper`` bound the box
    (NaN or +-inf: unbounded; a branch leaving it ends with a point on the bound);
    ``stop(u)`` returns a reason to end, or None. ``progress``
    shows a tqdm bar (a string is its description). ``on_point(u)`` is called at every
    accepted point before its tangent is computed (e.g. to move a phase condition's
    reference cycle to the new point; the residual may depend on it). ``names(i)`` says what
    component i of u is, for the message of a branch that leaves the box.
    """
    settings = settings or ContinuationSettings()
    settings.check()
    u0 = np.asarray(u0, dtype=float)
    N = u0.size
    s = np.ones(N) if scale is None else np.asarray(scale, dtype=float)
    if s.shape != (N,) or not np.all(s > 0):
        raise ContinuationError(f"scale must be {N} positive numbers")
    lo = np.full(N, -np.inf) if lower is None else np.asarray(lower, float).copy()
    hi = np.full(N, np.inf) if upper is None else np.asarray(upper, float).copy()
    lo[np.isnan(lo)], hi[np.isnan(hi)] = -np.inf, np.inf  # (nan_to_num made +-inf finite)
    monitors = dict(monitors or {})

    def rw(w):
        return residual(w * s)

    def jw(w):
        return _scale_columns(_as_jacobian(jacobian(w * s)), s)  # dr/dw = dr/du diag(s)

    J0 = jw(u0 / s)
    if not _finite(J0):
        return Branch(u0[None, :], np.zeros((1, N)), np.zeros(1), "start_failed",
                      "Jacobian not finite at the start point", [0],
                      {k: np.array([np.nan]) for k in monitors or {}}, [], s)
    t0 = null_tangent(J0)  # correct the start orthogonally to the curve
    start = newton(rw, jw, u0 / s, settings.tol, 2 * settings.max_iter,
                   border=(t0, float(t0 @ (u0 / s))), scale=np.ones(N))
    mon_values: dict[str, list[float]] = {k: [] for k in monitors}
    if not start.converged:
        return Branch(u0[None, :], np.zeros((1, N)), np.zeros(1), "start_failed",
                      f"start point did not converge: {start.message} (max|r| = "
                      f"{start.residual_norm:.3g})", [start.iterations],
                      {k: np.array([np.nan]) for k in monitors}, [], s)
    w = start.u
    if on_point is not None:
        on_point(w * s)
    ref = np.zeros(N)
    ref[-1] = 1.0
    if direction is not None:
        ref = np.asarray(direction, dtype=float) / s
    J = jw(w)
    if not _finite(J):
        return Branch((w * s)[None, :], np.zeros((1, N)), np.zeros(1), "singular",
                      "Jacobian not finite at the start", [start.iterations], {}, [], s)
    t = null_tangent(J)
    if t @ ref < 0:
        t = -t
    W, T, arc, iters = [w], [t], [0.0], [start.iterations]
    for k in monitors:
        mon_values[k].append(float(monitors[k](w * s)))
    h = settings.h0
    status, message = "max_steps", ""
    bar = _progress_bar(progress, settings.max_steps)
    try:
        for _ in range(settings.max_steps):
            while True:
                pred = w + h * t
                res = newton(rw, jw, pred, settings.tol, settings.max_iter,
                             border=(t, float(t @ pred)), scale=np.ones(N))
                if res.converged:
                    break
                h *= settings.shrink
                if h < settings.h_min:
                    status = "step_too_small"
                    message = (f"corrector failed with step {h / settings.shrink:.3g} > h_min "
                               f"= {settings.h_min:g}: {res.message} (max|r| = "
                               f"{res.residual_norm:.3g})")
                    break
            if status == "step_too_small":
                break
            w_new = res.u
            u_new = w_new * s
            if np.any(u_new < lo) or np.any(u_new > hi):
                status, message = "bounds", "left the box " + _which_bound(u_new, lo, hi, names)
                edge = _land_on_bound(rw, jw, w, w_new, lo / s, hi / s, settings)
                if edge is not None and np.linalg.norm(edge.u - w) > 1e-12 * (1 + np.linalg.norm(w)):
                    if on_point is not None:
                        on_point(edge.u * s)
                    W.append(edge.u)
                    J = jw(edge.u)
                    T.append(null_tangent(J, t) if _finite(J) else t)
                    arc.append(arc[-1] + float(np.linalg.norm(edge.u - w)))
                    iters.append(edge.iterations)
                    for k in monitors:
                        mon_values[k].append(float(monitors[k](edge.u * s)))
                    message += "; the last point lies on the bound"
                break
            reason = stop(u_new) if stop is not None else None
            if on_point is not None:
                on_point(u_new)
            J = jw(w_new)
            t_new = null_tangent(J, t) if _finite(J) else t
            W.append(w_new)
            T.append(t_new)
            arc.append(arc[-1] + float(np.linalg.norm(w_new - w)))
            iters.append(res.iterations)
            for k in monitors:
                mon_values[k].append(float(monitors[k](u_new)))
            if bar is not None:
                bar.update(1)
            if reason:
                status, message = "stopped", str(reason)
                break
            if len(W) > 3 and np.linalg.norm(w_new - W[0]) < 0.5 * h and t_new @ T[0] > 0.9:
                status, message = "closed", "returned to the start point: a closed curve"
                break
            w, t = w_new, t_new
            if res.iterations <= settings.easy_iterations:
                h = min(h * settings.grow, settings.h_max)
    finally:
        if bar is not None:
            bar.close()
    points = np.array(W) * s
    mons = {k: np.array(v) for k, v in mon_values.items()}
    events = [Event(k, int(i)) for k, v in mons.items()
              for i in np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)]
    events.sort(key=lambda e: e.index)
    return Branch(points, np.array(T), np.array(arc), status, message, iters, mons, events, s, h)


def _land_on_bound(rw, jw, w, w_new, lo, hi, settings) -> NewtonResult | None:
    """The curve's point on the first bound crossed between w and w_new (scaled), or None."""
    out = np.flatnonzero((w_new < lo) | (w_new > hi))
    i = int(out[0])
    bound = lo[i] if w_new[i] < lo[i] else hi[i]
    if w_new[i] == w[i]:
        return None
    frac = (bound - w[i]) / (w_new[i] - w[i])
    e = np.zeros(w.size)
    e[i] = 1.0
    res = newton(rw, jw, w + frac * (w_new - w), settings.tol, settings.max_iter,
                 border=(e, float(bound)), scale=np.ones(w.size))
    with np.errstate(over="ignore", invalid="ignore"):
        slack_lo, slack_hi = lo - 1e-12 * np.abs(lo), hi + 1e-12 * np.abs(hi)
    ok = res.converged and np.all(res.u >= slack_lo) and np.all(res.u <= slack_hi)
    return res if ok else None


def _which_bound(u: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 names: Callable[[int], str] | None = None) -> str:
    i = int(np.flatnonzero((u < lo) | (u > hi))[0])
    what = names(i) if names is not None else f"component {i}"
    return f"({what} = {u[i]:.6g}, bounds [{lo[i]:g}, {hi[i]:g}])"


def _progress_bar(progress: bool | str, total: int):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", desc=progress if isinstance(progress, str) else "continuation",
                leave=False)


def locate_event(residual: Residual, jacobian: Jacobian, branch: Branch, event: Event,
                 monitor: Callable[[np.ndarray], float], tol: float = 1e-10,
                 xtol: float = 1e-12, max_iter: int = 40) -> NewtonResult:
    """The point between ``branch.points[i]`` and ``[i+1]`` where ``monitor`` is zero.

    Secant (Illinois) on the scaled arclength from point i along its tangent; every trial
    is corrected back onto the curve (bordered Newton), so the result solves r(u) = 0 and
    monitor(u) ~ 0 (``xtol``: relative bracket width in arclength). Returns the corrected
    point, unconverged (with a message) if a correction fails.
    """
    s = branch.scale if branch.scale is not None else np.ones(branch.points.shape[1])
    i = event.index
    w0, t0 = branch.points[i] / s, branch.tangents[i]
    L = float(t0 @ (branch.points[i + 1] / s - w0))

    def rw(w):
        return residual(w * s)

    def jw(w):
        return _scale_columns(_as_jacobian(jacobian(w * s)), s)

    guess = {0.0: w0, L: branch.points[i + 1] / s}

    def point_at(h):
        start = min(guess, key=lambda k: abs(k - h))
        pred = w0 + h * t0
        pred = pred + (guess[start] - (w0 + start * t0))  # shift by the known curvature offset
        res = newton(rw, jw, pred, tol, 12, border=(t0, float(t0 @ (w0 + h * t0))),
                     scale=np.ones(s.size))
        if res.converged:
            guess[h] = res.u
        return res

    a, b = 0.0, L
    fa = float(monitor(branch.points[i]))
    fb = float(monitor(branch.points[i + 1]))
    best = NewtonResult(branch.points[i], True, 0, 0.0)
    for _ in range(max_iter):
        c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
        if not (min(a, b) < c < max(a, b)):
            c = 0.5 * (a + b)
        res = point_at(c)
        if not res.converged:
            return NewtonResult(res.u * s, False, res.iterations, res.residual_norm,
                                f"correction failed while locating {event.name}: {res.message}")
        fc = float(monitor(res.u * s))
        best = NewtonResult(res.u * s, True, res.iterations, res.residual_norm)
        if fc == 0 or abs(b - a) <= xtol * max(abs(L), 1e-300):
            break
        if fc * fb < 0:
            a, fa = b, fb
        else:
            fa /= 2  # Illinois: halve the stale end
        b, fb = c, fc
    return best
