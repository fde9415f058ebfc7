"""Solve a :class:`.problem.DesignProblem`: IPOPT on the active worst points, refreshed outside.

The semi-infinite problem  min w.d  s.t.  q(d; V, Fz) <= 0 for all (V, Fz) in the envelope
is solved by an exchange (active-set) method:

1. the envelope search (:mod:`.search`) finds the worst points of the current design;
2. IPOPT (CasADi ``nlpsol``) solves the finite problem with the margin constraints at the
   active points only: at each point every eigenvalue slot q_(k) <= 0 (see :mod:`.margin`:
   this covers modes that swap). The constraint values and their exact Jacobian come from
   numpy through a ``casadi.Callback`` with ``has_jacobian`` (the eigenvalue sensitivities;
   the Lagrangian Hessian is IPOPT's L-BFGS approximation). Variables are scaled to [0, 1]
   over their bounds;
3. the search is run again at IPOPT's optimum; worst points that violate the margin by
   more than ``feas_tol`` and are not yet active are added, and 2-3 repeat.

The finite problem is a relaxation of the envelope problem, so its optimum is a lower bound
of the objective; when the envelope search at that optimum finds no violation, it is the
optimum of the envelope problem (up to the search's resolution). If IPOPT finds the finite
problem infeasible (or the margin cannot be met at an active point), the same machinery
minimizes t subject to q <= t instead: the best margin reachable within the bounds, reported
with status ``infeasible``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..linear.equilibrium import EquilibriumError
from .margin import Counter, point_margins
from .search import EnvelopeSearch

IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass
class SolveOptions:
    """Settings: ``feas_tol`` margin violation accepted [1/s or -]; ``max_outer`` exchange
    iterations; ``n_v``/``n_fz`` envelope search grid; IPOPT ``tol`` and ``max_iter``."""

    feas_tol: float = 1e-7
    max_outer: int = 20
    n_v: int = 24
    n_fz: int = 41
    tol: float = 1e-10
    max_iter: int = 300
    merge: float = 1e-6  # points closer than this (relative to the envelope span) are one
    ipopt: dict = field(default_factory=dict)


class _MarginConstraints:
    """q at the active points, slots fixed per solve; values and Jacobian cached per design."""

    def __init__(self, problem, points: list[dict], counter: Counter, u0: np.ndarray | None = None):
        self.problem, self.points, self.counter = problem, points, counter
        self.span = problem.upper - problem.lower
        d0 = problem.initial() if u0 is None else self.design(u0)
        self.slots = [point_margins(problem.model, problem.margin, problem.params(d0, pt),
                                    None, problem.exclude_modes, counter).q.size
                      for pt in points]
        self._key = None

    @property
    def size(self) -> int:
        return int(sum(self.slots))

    def design(self, u: np.ndarray) -> np.ndarray:
        return self.problem.lower + self.span * np.asarray(u, dtype=float).ravel()

    def evaluate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = np.asarray(u, dtype=float).tobytes()
        if key != self._key:
            pr = self.problem
            d = self.design(u)
            qs, jac = [], []
            for pt, k in zip(self.points, self.slots, strict=True):
                try:
                    pm = point_margins(pr.model, pr.margin, pr.params(d, pt), pr.names,
                                       pr.exclude_modes, self.counter)
                except EquilibriumError:  # IPOPT's trial step left the model's domain: NaN
                    qs.append(np.full(k, np.nan))  # makes IPOPT shorten the step
                    jac.append(np.zeros((k, d.size)))
                    continue
                q, dq = pm.q[:k], pm.dq[:k]
                if q.size < k:  # a mode left the kept set: repeat the last slot
                    q = np.r_[q, np.repeat(q[-1:], k - q.size)]
                    dq = np.vstack([dq, np.repeat(dq[-1:], k - len(dq), axis=0)])
                qs.append(q)
                jac.append(dq * self.span)
            self._key, self._val = key, (np.concatenate(qs), np.vstack(jac))
        return self._val


class _Jacobian(ca.Callback):
    def __init__(self, cons: _MarginConstraints, n: int):
        ca.Callback.__init__(self)
        self.cons, self.n = cons, n
        self.construct("margin_jac", {})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1) if i == 0 else ca.Sparsity.dense(self.cons.size, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.cons.size, self.n)

    def eval(self, arg):
        return [ca.DM(self.cons.evaluate(np.array(arg[0]))[1])]


class _Margins(ca.Callback):
    def __init__(self, cons: _MarginConstraints, n: int):
        ca.Callback.__init__(self)
        self.cons, self.n, self._alive = cons, n, []
        self.construct("margins", {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.cons.size, 1)

    def eval(self, arg):
        return [ca.DM(self.cons.evaluate(np.array(arg[0]))[0])]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        jac = _Jacobian(self.cons, self.n)
        self._alive.append(jac)  # CasADi holds no Python reference: keep every one alive
        return jac


def _nlp_solve(problem, points, u0, opts: SolveOptions, counter: Counter, feasibility: bool):
    """One IPOPT solve on fixed active points. Returns (u, t, status, iterations)."""
    n = len(problem.variables)
    cons = _MarginConstraints(problem, points, counter, u0)
    g_fun = _Margins(cons, n)
    u = ca.MX.sym("u", n)
    t = ca.MX.sym("t")
    scale = problem.upper - problem.lower
    w = problem.weight_vector * scale
    w_norm = float(np.sum(np.abs(w))) or 1.0
    f = t if feasibility else ca.dot(ca.DM(w / w_norm), u)
    nlp = {"x": ca.vertcat(u, t), "f": f, "g": g_fun(u) - t}
    ip = {"tol": opts.tol, "constr_viol_tol": opts.tol, "acceptable_tol": 1e-8,
          "hessian_approximation": "limited-memory", "print_level": 0, "max_iter": opts.max_iter,
          "sb": "yes", **opts.ipopt}
    solver = ca.nlpsol("design", "ipopt", nlp, {"ipopt": ip, "print_time": False})
    q0, _ = cons.evaluate(u0)
    t0 = float(max(np.max(q0), 0.0)) if feasibility else 0.0
    t_lo, t_hi = (-1e6, 1e6) if feasibility else (0.0, 0.0)
    sol = solver(x0=np.r_[u0, t0], lbx=np.r_[np.zeros(n), t_lo], ubx=np.r_[np.ones(n), t_hi],
                 lbg=-np.inf, ubg=0.0)
    stats = solver.stats()
    x = np.array(sol["x"]).ravel()
    return np.clip(x[:n], 0.0, 1.0), float(x[n]), stats["return_status"], int(stats["iter_count"])


def _merge(points: list[dict], new: dict, problem, rel: float) -> bool:
    """True if ``new`` is (within ``rel`` of the envelope span) already in ``points``."""
    env = problem.envelope
    sv, sf = max(env.v_hi - env.v_lo, 1.0), max(env.fz_hi - env.fz_lo, 1.0)
    return any(abs(p["V"] - new["V"]) <= rel * sv and abs(p["Fz"] - new["Fz"]) <= rel * sf
               and all(abs(p.get(k, 0.0) - new.get(k, 0.0)) <= rel * max(abs(new.get(k, 0.0)), 1e-30)
                       for k in new if k not in ("V", "Fz"))
               for p in points)


def exchange(problem, search, opts: SolveOptions, counter: Counter, feasibility: bool = False,
             u0: np.ndarray | None = None, history: list | None = None):
    """The exchange loop (module doc). ``search(d) -> [(overrides, q), ...]`` worst first.

    Returns (u scaled to [0, 1], worst [(overrides, q)] at u, status, history, active points)."""
    span = problem.upper - problem.lower
    u = (problem.initial() - problem.lower) / span if u0 is None else np.asarray(u0, float)
    history = [] if history is None else history
    worst = search(problem.lower + span * u)
    active: list[dict] = []
    for pt, q in worst:
        if not active or q > -abs(opts.feas_tol) or q >= worst[0][1] - 1e-12:
            if not _merge(active, pt, problem, opts.merge):
                active.append(pt)
    status = "max_outer"
    for it in range(opts.max_outer):
        t0 = time.perf_counter()
        u, t, ip_status, ip_iter = _nlp_solve(problem, active, u, opts, counter, feasibility)
        d = problem.lower + span * u
        worst = search(d)
        q_max = worst[0][1]
        history.append({"phase": "feasibility" if feasibility else "design", "iteration": it,
                        **{n: float(v) for n, v in zip(problem.names, d, strict=True)},
                        "objective": problem.objective(d), "t": t, "max_margin": q_max,
                        "active_points": len(active), "ipopt_status": ip_status,
                        "ipopt_iterations": ip_iter, "time_s": time.perf_counter() - t0})
        if not feasibility and ip_status not in IPOPT_OK:
            status = "nlp_failed:" + ip_status
            break
        limit = t + opts.feas_tol if feasibility else opts.feas_tol
        if q_max <= limit:
            status = "converged"
            break
        added = [pt for pt, q in worst if q > limit and not _merge(active, pt, problem, opts.merge)]
        if not added:
            status = "stalled"  # the worst point is active but still violated
            break
        active.extend(added)
    return u, worst, status, history, active


def envelope_search(problem, opts: SolveOptions, counter: Counter):
    """``search(d)`` for :func:`exchange`: the worst points of the envelope at design d."""
    es = EnvelopeSearch(problem, opts.n_v, opts.n_fz, counter=counter)

    def search(d):
        res = es.run(problem.params(d))
        return [({"V": w.V, "Fz": w.Fz}, w.q) for w in res.points]

    return search


def solve_design(problem, opts: SolveOptions | None = None, uncertain=None, boundaries: bool = True):
    """Minimum-objective design meeting the margin on the envelope -> :class:`.result.DesignResult`.

    With ``uncertain`` (a list of :class:`.robust.Uncertain`) the margin must hold for the
    worst case over their intervals too (robust design: the search returns worst
    (V, Fz, theta) points). ``boundaries`` adds the stability boundaries before/after for the
    figure.
    """
    from .result import DesignResult, describe_points

    opts = opts or SolveOptions()
    counter = Counter()
    if uncertain:
        from .robust import check_uncertain, robust_search

        check_uncertain(problem, uncertain)
        search = robust_search(problem, uncertain, opts, counter)
    else:
        search = envelope_search(problem, opts, counter)
    t0 = time.perf_counter()
    u, worst, status, history, active = exchange(problem, search, opts, counter)
    if status != "converged":
        # the worst-case margin is not convex in d: start the feasibility phase from the best of
        # the last design, the bounds' corners (all lower / all upper) and the centre
        starts = [u, np.zeros_like(u), np.ones_like(u), np.full_like(u, 0.5)]
        span = problem.upper - problem.lower
        u_start = min(starts, key=lambda z: search(problem.lower + span * z)[0][1])
        u_f, worst_f, st_f, history, active_f = exchange(problem, search, opts, counter, True,
                                                         u_start, history)
        if worst_f[0][1] > opts.feas_tol:
            status, u, worst, active = "infeasible", u_f, worst_f, active_f
        else:  # a feasible design exists: optimize again from it
            u, worst, status, history, active = exchange(problem, search, opts, counter, False,
                                                         u_f, history)
            if status != "converged":
                status = "failed:" + status
    else:
        status = "optimal"
    elapsed = time.perf_counter() - t0
    d = problem.lower + (problem.upper - problem.lower) * u
    res = DesignResult(problem=problem.describe(), status=status,
                       design=dict(zip(problem.names, map(float, d), strict=True)),
                       objective=problem.objective(d), max_margin=float(worst[0][1]),
                       worst_points=describe_points(problem, d, [pt for pt, _ in worst]),
                       active_points=describe_points(problem, d, active),
                       history=history, counts=counter.as_dict(), time_s=elapsed)
    if res.feasible:
        from .postopt import optimum_sensitivity

        fixed = [n for n in problem.model.param_names if n not in (*problem.names, "V", "Fz")]
        res.extra["optimum_sensitivity"] = optimum_sensitivity(problem, res.design, res.worst_points,
                                                               fixed, tol=max(10 * opts.feas_tol, 1e-6))
    if boundaries:
        res.add_boundaries(problem, problem.initial(), d)
    return res
