"""Named CasADi functions of a symbolic model, with fixed signatures.

Every model yields the same set (n states, np parameters, ny outputs), all dense:

=========  ==========================  ======================================
name       inputs -> output            meaning
=========  ==========================  ======================================
f          (x[n], p[np]) -> [n]        x_dot = M(x,p)^-1 F(x,p)
f_x        (x, p) -> [n x n]           df/dx
f_p        (x, p) -> [n x np]          df/dp
f_xp       (x, p) -> [n*n x np]        d vec(f_x) / dp (column-major vec)
f_xx_dir   (x, p, d[n]) -> [n*n]       d vec(f_x) / dx . d (directional; for the
                                       equilibrium-shift term of sensitivities)
f_b        (x, p, u[n], v[n]) -> [n]   B(u, v) = sum_jk d2f/dx_j dx_k u_j v_k, the
                                       second multilinear derivative (Hopf l1)
f_c        (x, p, u, v, w[n]) -> [n]   C(u, v, w), the third multilinear derivative
out        (x, p) -> [ny]              named algebraic outputs
xeq        (p) -> [n]                  start point of the equilibrium solve
dae        (t, x, z, p, u) -> (ode,    the CasADi integrator signature (CVODES);
            alg, quad, zero)           z, u, alg, quad, zero are empty
=========  ==========================  ======================================

The mass matrix is solved inside CasADi (``ca.solve``), never symbolically in sympy.
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

from ..model.symbolic import SymbolicModel
from .translate import Translator

FUNCTION_NAMES = ("f", "f_x", "f_p", "f_xp", "f_xx_dir", "f_b", "f_c", "out", "xeq", "dae")

#: Functions whose CasADi Jacobian is also generated (needed when CasADi itself
#: differentiates them, e.g. CVODES' Newton iteration). Kept minimal: a generated
#: Jacobian of f_xp would blow the C up (docs/codegen.md).
WITH_JACOBIAN = ("dae",)


def _translate_with_cse(tr: Translator, exprs: list[sp.Expr]) -> list[ca.SX]:
    """CSE in sympy first (shares partial sums/products the memo cannot see)."""
    replacements, reduced = sp.cse(exprs, optimizations=None, order="none")
    for sym, sub in replacements:
        tr._memo[sym] = tr(sub)
    return [tr(e) for e in reduced]


def casadi_functions(model: SymbolicModel) -> dict[str, ca.Function]:
    """Build all named functions of ``model`` (see module docstring)."""
    n, npar = len(model.states), len(model.params)
    x = ca.SX.sym("x", n)
    p = ca.SX.sym("p", npar)
    tr = Translator({**{s: x[i] for i, s in enumerate(model.states)},
                     **{s: p[i] for i, s in enumerate(model.params)}})
    mass_list = list(model.mass)
    out_exprs = list(model.outputs.values())
    exprs = mass_list + list(model.forcing) + out_exprs
    translated = _translate_with_cse(tr, exprs)
    M = ca.reshape(ca.vertcat(*translated[: n * n]), n, n).T  # sympy is row-major
    F = ca.vertcat(*translated[n * n: n * n + n])
    y = ca.vertcat(*translated[n * n + n:]) if out_exprs else ca.SX(0, 1)
    diagonal = model.mass.is_diagonal()
    rhs = F / ca.diag(M) if diagonal else ca.solve(M, F)
    jx = ca.jacobian(rhs, x)
    jp = ca.jacobian(rhs, p)
    jxp = ca.jacobian(ca.vec(jx), p)
    d = ca.SX.sym("d", n)
    jxx_d = ca.jtimes(ca.vec(jx), x, d)
    # B and C as directional derivatives (forward AD of forward AD): O(size of f) each,
    # never the n^2 / n^3 tensors
    u, v, w = (ca.SX.sym(name, n) for name in "uvw")
    b_uv = ca.jtimes(ca.jtimes(rhs, x, u), x, v)
    c_uvw = ca.jtimes(b_uv, x, w)
    p_only = Translator({s: p[i] for i, s in enumerate(model.params)})
    xeq = p_only.matrix(sp.Matrix(model.equilibrium_guess))
    opts = {"cse": True}
    dense = ca.densify
    t = ca.SX.sym("t")
    empty = ca.SX(0, 1)
    return {
        "f": ca.Function("f", [x, p], [dense(rhs)], ["x", "p"], ["xdot"], opts),
        "f_x": ca.Function("f_x", [x, p], [dense(jx)], ["x", "p"], ["f_x"], opts),
        "f_p": ca.Function("f_p", [x, p], [dense(jp)], ["x", "p"], ["f_p"], opts),
        "f_xp": ca.Function("f_xp", [x, p], [dense(jxp)], ["x", "p"], ["f_xp"], opts),
        "f_xx_dir": ca.Function("f_xx_dir", [x, p, d], [dense(jxx_d)], ["x", "p", "d"],
                                ["f_xx_dir"], opts),
        "f_b": ca.Function("f_b", [x, p, u, v], [dense(b_uv)], ["x", "p", "u", "v"], ["B"], opts),
        "f_c": ca.Function("f_c", [x, p, u, v, w], [dense(c_uvw)], ["x", "p", "u", "v", "w"],
                           ["C"], opts),
        "out": ca.Function("out", [x, p], [dense(y)], ["x", "p"], ["y"], opts),
        "xeq": ca.Function("xeq", [p], [dense(xeq)], ["p"], ["x"], opts),
        "dae": ca.Function(
            "dae", [t, x, empty, p, empty], [rhs, empty, empty, empty],
            ["t", "x", "z", "p", "u"], ["ode", "alg", "quad", "zero"], opts,
        ),
    }
