"""C of the run routine's right-hand side, emitted from a CasADi function's instruction list.

CasADi's own C calls libm for every sin, cos, atan and pow, and each call clobbers all vector
registers while ~90 temporaries are live, so the compiler spills around it. This emitter writes
the same instruction sequence as straight-line C in single assignment (one ``const double``
per instruction, so the compiler allocates registers freely) with three changes, each exact up
to rounding:

* sin, cos, atan and pow become the inline kernels of ``codegen/kernels.h`` (libm outside
  their ranges; accuracy in docs/codegen.md);
* a value divided by more than once gets one reciprocal, and the divisions become products;
* a constant integer power is a chain of products, a constant half-integer power a square
  root times one.

The emitted function is ``int <name>(const double *a0, ..., double *r0, ...)`` (dense inputs
and outputs, no work arrays) and returns 0. An operation the table does not know raises
:class:`EmitError`; the build then emits a function that returns 1, and the run routine
calls CasADi's function instead.
"""

from __future__ import annotations

from collections import Counter

import casadi as ca

#: bump when the emitted C changes for the same instructions: part of the content hash
EMIT_VERSION = "5"

_UNARY = {
    ca.OP_NEG: "(-{0})", ca.OP_EXP: "exp({0})", ca.OP_LOG: "log({0})", ca.OP_SQRT: "sqrt({0})",
    ca.OP_SQ: "({0}*{0})", ca.OP_TWICE: "(2.*{0})", ca.OP_SIN: "nlg_sin({0})",
    ca.OP_COS: "nlg_cos({0})", ca.OP_TAN: "tan({0})", ca.OP_ASIN: "asin({0})",
    ca.OP_ACOS: "acos({0})", ca.OP_ATAN: "nlg_atan({0})", ca.OP_NOT: "(!{0})",
    ca.OP_FLOOR: "floor({0})", ca.OP_CEIL: "ceil({0})", ca.OP_FABS: "fabs({0})",
    ca.OP_SIGN: "({0}<0 ? -1. : {0}>0 ? 1. : {0})", ca.OP_ERF: "erf({0})",
    ca.OP_INV: "(1./{0})", ca.OP_SINH: "sinh({0})", ca.OP_COSH: "cosh({0})",
    ca.OP_TANH: "tanh({0})", ca.OP_ASINH: "asinh({0})", ca.OP_ACOSH: "acosh({0})",
    ca.OP_ATANH: "atanh({0})", ca.OP_LOG1P: "log1p({0})", ca.OP_EXPM1: "expm1({0})",
    ca.OP_ASSIGN: "{0}",
}
_BINARY = {
    ca.OP_ADD: "({0}+{1})", ca.OP_SUB: "({0}-{1})", ca.OP_MUL: "({0}*{1})",
    ca.OP_DIV: "({0}/{1})", ca.OP_POW: "nlg_pow({0},{1})", ca.OP_LT: "({0}<{1})",
    ca.OP_LE: "({0}<={1})", ca.OP_EQ: "({0}=={1})", ca.OP_NE: "({0}!={1})",
    ca.OP_AND: "({0}&&{1})", ca.OP_OR: "({0}||{1})", ca.OP_FMOD: "fmod({0},{1})",
    ca.OP_COPYSIGN: "copysign({0},{1})", ca.OP_IF_ELSE_ZERO: "({0}?{1}:0.)",
    ca.OP_FMIN: "nlg_fmin({0},{1})", ca.OP_FMAX: "nlg_fmax({0},{1})", ca.OP_ATAN2: "atan2({0},{1})",
    ca.OP_HYPOT: "hypot({0},{1})", ca.OP_REMAINDER: "remainder({0},{1})",
}


def operation_counts(fun: ca.Function) -> dict[str, int]:
    """How often each operation occurs in an SX function (inputs, outputs, constants left out),
    most frequent first, e.g. {"mul": 236, "add": 83, ..., "pow": 1}."""
    names = {}
    for k in dir(ca):
        if k.startswith("OP_"):
            names.setdefault(getattr(ca, k), k[3:].lower())
    skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST}
    c = Counter(names[fun.instruction_id(i)] for i in range(fun.n_instructions())
                if fun.instruction_id(i) not in skip)
    return dict(c.most_common())


class EmitError(ValueError):
    """An instruction the emitter has no C for."""


def _power(base: str, e: float) -> str | None:
    """C for base**e by products (and one sqrt) when e is a small integer or half-integer."""
    if e == 0:
        return "1."
    neg, a = e < 0, abs(e)
    half = a % 1 == 0.5
    k = int(a - 0.5) if half else int(a)
    if (a % 1 not in (0.0, 0.5)) or k > 8:
        return None
    factors = [base] * k + ([f"sqrt({base})"] if half else [])
    prod = "*".join(factors)
    return f"(1./({prod}))" if neg else f"({prod})"


def _literal(v: float) -> str:
    if v != v:
        return "NAN"
    if v in (float("inf"), float("-inf")):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return repr(float(v))


#: the lane variants of the kernels (codegen/kernels.h): the same bits, ``bad`` set where the
#: scalar kernel would call libm
_LANE = {
    ca.OP_SIN: "nlg_sin_l({0},&bad)", ca.OP_COS: "nlg_cos_l({0},&bad)",
    ca.OP_ATAN: "nlg_atan_l({0},&bad)", ca.OP_POW: "nlg_pow_l({0},{1},&bad)",
}


#: the small-angle lane kernels (kernels.h) for the sin and cos of an angle of the structure
_SMALL = {ca.OP_SIN: "nlg_sin_sl({0},&bad)", ca.OP_COS: "nlg_cos_sl({0},&bad)"}


def _angles(ids: list[int], ins: list, operands: list[list[str]]) -> set[str]:
    """The SSA names that are an angle of the structure: a state (input 0) itself, or a state
    plus or minus a term of the other inputs and constants (e.g. psi, beta + rake). Their sin and
    cos are expected within pi/4 of zero (the strut's deflections), where the lane function
    ``<name>_lanes_small`` takes the small kernel alone."""
    fixed: set[str] = set()   # no state in it
    angle: set[str] = set()
    for k, op in enumerate(ids):
        v, args = f"v{k}", operands[k]
        if op == ca.OP_OUTPUT:
            continue
        if op == ca.OP_CONST or (op == ca.OP_INPUT and ins[k][0] != 0):
            fixed.add(v)
        elif op == ca.OP_INPUT:
            angle.add(v)
        elif args and all(a in fixed for a in args):
            fixed.add(v)
        elif op in (ca.OP_ADD, ca.OP_SUB) and ((args[0] in angle and args[1] in fixed)
                                               or (args[0] in fixed and args[1] in angle)):
            angle.add(v)
        elif op in (ca.OP_NEG, ca.OP_ASSIGN) and args[0] in angle:
            angle.add(v)
    return angle


def emit_function(fun: ca.Function, name: str, lanes: bool = False, only: int | None = None,
                  small_angles: bool = False) -> str:
    """C text of ``fun`` (an SX function) as ``int name(inputs..., outputs...)``.

    ``only``: instead ``int name(inputs..., double *r0)`` writing element ``only`` of the first
    output to r0[0], from the instructions it needs (the same operations as in the whole
    function, reciprocals included, so the same bits).

    ``lanes``: instead ``nlg_int name(inputs..., outputs..., nlg_int *bad)`` over NLG_LANES points at
    once, every input and output laid out point-minor (element i of lane l at [i NLG_LANES + l]),
    one loop the compiler vectorizes (``#pragma omp simd``); the lane kernels give the scalar
    function's bits and set ``bad[l]`` where the scalar one would call libm (NLG_BAD_LIBM); it
    returns the OR of the flags (an ``omp simd`` reduction; the caller scans ``bad`` only if set).
    ``small_angles`` (with ``lanes``): the sin and cos of an angle of the structure (input 0 holds
    the states; :func:`_angles`) by the small-angle kernels, which give the same bits within pi/4
    and set NLG_BAD_RANGE outside it."""
    if not fun.is_a("SXFunction"):
        raise EmitError(f"{fun.name()} is not an SX function")
    def _at(j: int) -> str:
        return f"{j}*NLG_LANES+l" if lanes else str(j)

    n = fun.n_instructions()
    ids, ins, outs, operands = _ssa(fun)
    # how often each value is a denominator
    const = {f"v{k}": float(fun.instruction_constant(k)) for k in range(n) if ids[k] == ca.OP_CONST}
    denominators = Counter(operands[k][1] for k in range(n) if ids[k] == ca.OP_DIV)
    shared = {v for v, c in denominators.items() if c > 1 and v not in const}
    needed = None if only is None else _needed(ids, outs, operands, only)
    angles = _angles(ids, ins, operands) if lanes and small_angles else set()
    lines: list[str] = []
    recips: set[str] = set()
    for k in range(n):
        op, args = ids[k], operands[k]
        if needed is not None and k not in needed:
            continue
        if op == ca.OP_OUTPUT:
            oi, nz = outs[k]
            lines.append(f"  r{oi}[{_at(nz)}] = {args[0]};" if only is None else f"  r0[0] = {args[0]};")
            continue
        v = f"v{k}"
        if op == ca.OP_CONST:
            expr = _literal(const[v])
        elif op == ca.OP_INPUT:
            expr = f"a{ins[k][0]}[{_at(ins[k][1])}]"
        elif op == ca.OP_DIV and args[1] in shared:
            r = f"q{args[1][1:]}"
            if r not in recips:
                lines.append(f"  const double {r} = 1. / {args[1]};")
                recips.add(r)
            expr = f"({args[0]}*{r})"
        elif op == ca.OP_CONSTPOW:
            e = const.get(args[1])
            expr = (_power(args[0], e) if e is not None else None) or f"pow({args[0]},{args[1]})"
        elif op in _SMALL and args[0] in angles:
            expr = _SMALL[op].format(*args)
        elif lanes and op in _LANE:
            expr = _LANE[op].format(*args)
        elif op in _UNARY:
            expr = _UNARY[op].format(*args)
        elif op in _BINARY:
            expr = _BINARY[op].format(*args)
        else:
            raise EmitError(f"{fun.name()}: no C for CasADi operation {op}")
        lines.append(f"  const double {v} = {expr};")
    written = {tuple(outs[k]) for k in range(n) if ids[k] == ca.OP_OUTPUT}
    if only is None:
        lines += [f"  r{i}[{_at(j)}] = 0.;" for i in range(fun.n_out()) for j in range(fun.nnz_out(i))
                  if (i, j) not in written]
    elif (0, only) not in written:
        lines.append("  r0[0] = 0.;")
    params = [f"const double *restrict a{i}" for i in range(fun.n_in())]
    params += [f"double *restrict r{i}" for i in range(fun.n_out() if only is None else 1)]
    if not lanes:
        head = f"int {name}({', '.join(params)}) {{"
        return "\n".join([head, *lines, "  return 0;", "}"]) + "\n"
    head = f"nlg_int {name}({', '.join([*params, 'nlg_int *restrict bad_out'])}) {{"
    loop = ["  nlg_int any = 0;", "#pragma omp simd reduction(|:any)",
            "  for (int l = 0; l < NLG_LANES; l++) {", "  nlg_int bad = 0;"]
    return "\n".join([head, *loop, *lines, "  bad_out[l] = bad;", "  any |= bad;", "  }",
                      "  return any;", "}"]) + "\n"


def _ssa(fun: ca.Function) -> tuple[list[int], list, list, list[list[str]]]:
    """(operation ids, inputs, outputs, operands) of ``fun``'s instructions; the operands are
    SSA names, v<k> the value of instruction k (work elements are reused, names are not)."""
    n = fun.n_instructions()
    ids = [fun.instruction_id(k) for k in range(n)]
    ins = [fun.instruction_input(k) for k in range(n)]
    outs = [fun.instruction_output(k) for k in range(n)]
    reg: dict[int, str] = {}
    operands: list[list[str]] = []
    for k in range(n):
        op = ids[k]
        if op == ca.OP_OUTPUT:
            operands.append([reg[ins[k][0]]])
            continue
        operands.append([] if op in (ca.OP_CONST, ca.OP_INPUT) else [reg[i] for i in ins[k]])
        reg[outs[k][0]] = f"v{k}"
    return ids, ins, outs, operands


def small_angle_sites(fun: ca.Function) -> int:
    """How many sin and cos of ``fun`` take an angle of the structure (:func:`_angles`), i.e. the
    small-angle kernel in ``<name>_lanes_small``."""
    ids, ins, _, operands = _ssa(fun)
    angles = _angles(ids, ins, operands)
    return sum(1 for op, a in zip(ids, operands, strict=True) if op in _SMALL and a[0] in angles)


def _needed(ids: list[int], outs: list, operands: list[list[str]], only: int) -> set[int]:
    """The instructions that element ``only`` of output 0 depends on (its output instruction
    included), by a backward pass over the SSA names v<k>."""
    live: set[str] = set()
    keep: set[int] = set()
    for k in range(len(ids) - 1, -1, -1):
        if ids[k] == ca.OP_OUTPUT:
            hit = tuple(outs[k]) == (0, only)
        else:
            hit = f"v{k}" in live
        if hit:
            keep.add(k)
            live.update(operands[k])
    return keep


def emitted_source(fun: ca.Function, name: str, kernels: str, lanes: bool = True) -> tuple[str, bool]:
    """(C file text, whether ``fun`` was emitted): the kernels, the function and (``lanes``) its
    lane variants ``<name>_lanes`` and ``<name>_lanes_small`` (the small-angle kernels at the
    ``<name>_lanes_small_sites`` sin and cos of an angle; without such sites it calls
    ``<name>_lanes``), with ``<name>_lanes_n``, their NLG_LANES, and ``<name>_lanes_int_bytes``,
    the size of their flags' nlg_int; or, when ``fun`` has an operation without C here, stubs of
    the same names (the scalar one returns 1); and ``<name>_emitted``, 1 or 0."""
    params = ([f"const double *a{i}" for i in range(fun.n_in())]
              + [f"double *r{i}" for i in range(fun.n_out())])
    args = ", ".join(params)
    sites = small_angle_sites(fun) if lanes else 0
    call_full = (f"nlg_int {name}_lanes_small({args}, nlg_int *bad) {{ return {name}_lanes("
                 + ", ".join([p.rsplit("*", 1)[1] for p in params] + ["bad"]) + "); }\n")
    try:
        body = emit_function(fun, name)
        if lanes:
            body += "\n" + emit_function(fun, f"{name}_lanes", lanes=True)
            body += "\n" + (emit_function(fun, f"{name}_lanes_small", lanes=True, small_angles=True)
                            if sites else call_full)
        ok = True
    except EmitError:
        body = f"int {name}({args}) {{ return 1; }}\n"
        if lanes:
            body += f"nlg_int {name}_lanes({args}, nlg_int *bad) {{ (void)bad; return 0; }}\n" + call_full
        ok, sites = False, 0
    text = f"{kernels}\n{body}\nconst int {name}_emitted = {int(ok)};\n"
    if lanes:
        text += (f"const int {name}_lanes_n = NLG_LANES;\n"
                 f"const int {name}_lanes_int_bytes = (int)sizeof(nlg_int);\n"
                 f"const int {name}_lanes_small_sites = {sites};\n")
    return text, ok


def emitted_output_table(fun: ca.Function, name: str) -> str:
    """C of each element j of ``fun``'s one (dense vector) output on its own, ``int
    <name>_<j>(inputs..., double *r0)`` writing r0[0] (only the instructions that element needs),
    with the table ``<name>_one[]`` of them and its length ``<name>_one_n``: the run routine
    evaluates only the outputs a run keeps (a map's metrics read one of 16). When an element has
    an operation without C here the table is empty (``<name>_one_n`` = 0) and the run routine
    evaluates the whole function instead."""
    n = fun.nnz_out(0) if fun.n_out() == 1 and fun.sparsity_out(0).is_dense() else 0
    try:
        bodies = [emit_function(fun, f"{name}_{j}", only=j) for j in range(n)]
    except EmitError:
        bodies, n = [], 0
    table = ", ".join(f"{name}_{j}" for j in range(n)) or "0"
    args = ", ".join(["const double *"] * fun.n_in() + ["double *"])
    return ("\n".join(bodies) + f"\nint (*const {name}_one[])({args}) = {{{table}}};\n"
            f"const int {name}_one_n = {n};\n")
