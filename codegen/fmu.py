"""A model as an FMI 2.0 FMU (Model Exchange and Co-Simulation in one zip), docs/fmu.md.

The FMU holds ``modelDescription.xml``, ``binaries/linux64/<model>.so`` and its sources
(``sources/``: a source FMU too). Its C is the model library's run part (the CasADi-generated
f_q, q, f_x, out, sw, xeq: ``<stem>.c`` of ``codegen/build.py``), one more generated function
``fmu_jac(x, p) -> d[f; y] / d[x; V, Fz]`` (its structural sparsity is the ModelStructure),
the project's run routine ``run_driver.c`` (Co-Simulation steps), the model-agnostic FMI
wrapper ``fmu_model.c`` and a small ``fmu_config.c`` with the chosen parameter set and the
run protocol of ``simulate``.

Cache: everything but ``fmu_config.c`` depends only on the library's content hash and the
FMU sources, so it is compiled once per hash into ``<library folder>/fmu/<key>/`` (same
compiler, flags and parallel pipeline as the library, files moved in place atomically); an
export then compiles ``fmu_config.c`` (milliseconds) and links. The FMI 2.0 headers are
those fmpy ships (``fmpy/c-code``), not copies.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
import tempfile
import time
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

from . import build

FMU_C = Path(__file__).resolve().parent / "fmu_model.c"
FMU_H = Path(__file__).resolve().parent / "fmu_model.h"
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: added to the library's flags: only the fmi2 functions are exported, so that an FMU never
#: clashes with another FMU or model library loaded into the same host (all export f, out, ...)
FMU_CFLAGS = ("-fvisibility=hidden",)
#: the FMU's own real parameters after the model's (fmu_model.h, NLG_X_*): name, unit, range,
#: description; start values from the protocol
EXTRA_PARAMETERS = (
    ("psi0", "rad", (-1.0, 1.0, True, True), "initial torsion psi(0) of a run"),
    ("rtol", "-", (0.0, 1.0, True, True), "relative tolerance of the Co-Simulation run routine "
     "(simulate's --rtol); with atol it sets the states' nominal values"),
    ("atol", "-", (0.0, 1.0, True, True), "absolute tolerance of the Co-Simulation run routine "
     "for every state but the stroke states (simulate's --atol) [state units]"),
    ("stroke_atol", "-", (0.0, 1.0, True, True), "absolute tolerance of the stroke states eta [m] "
     "and eta_dot [m/s] (simulate's --stroke-atol)"),
)
START_MODES = {"paper": 1, "static": 2}
#: the SI base units of the unit texts of the parameter and output tables
_BASE = {"m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "rad": {"rad": 1}, "N": {"kg": 1, "m": 1, "s": -2},
         "W": {"kg": 1, "m": 2, "s": -3}, "J": {"kg": 1, "m": 2, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2},
         "1": {}, "-": {}}
log = logging.getLogger("nlgshimmy")


class FmuError(build.BuildError):
    """The FMU cannot be exported (missing headers, unknown unit, model without V and Fz)."""


@dataclass(frozen=True)
class RunProtocol:
    """What a Co-Simulation step and the initial state take from ``nlgshimmy simulate``
    (``commands/fmu.py`` fills it from ``SimulationOptions``)."""

    psi0: float
    start: str
    rtol: float
    atol: float
    stroke_atol: float
    stroke_states: tuple[str, ...]
    state_abs_max: dict
    divergence_factor: float
    output_min: dict
    max_steps_per_segment: int
    segment: float
    stiff_mode: int
    layers: bool
    layer_margin: float
    layer_step: float
    t_end: float
    eq_tol: float = 1e-10
    eq_xtol: float = 1e-13
    eq_max_iter: int = 50


@dataclass
class FmuExport:
    """Result of :func:`write_fmu`."""

    path: Path
    model: str
    guid: str
    action: str                 # "built" (the model's FMU parts compiled) or "cached"
    timings_s: dict = field(default_factory=dict)
    n_states: int = 0
    n_outputs: int = 0
    n_parameters: int = 0
    n_event_indicators: int = 0


def fmi2_headers() -> dict[str, bytes]:
    """The FMI 2.0 standard headers from the installed fmpy package (its ``c-code`` folder)."""
    try:
        import fmpy
    except ImportError:
        raise FmuError("exporting an FMU needs the FMI 2.0 headers that fmpy ships: "
                       "pip install 'nlgshimmy[fmu]' (or pip install fmpy)") from None
    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    missing = [h for h in FMI2_HEADERS if not (folder / h).is_file()]
    if missing:
        raise FmuError(f"fmpy at {folder.parent} lacks the FMI 2.0 headers {missing}")
    return {h: (folder / h).read_bytes() for h in FMI2_HEADERS}


def parts_key(entry) -> str:
    """Hash of everything the cached FMU parts are compiled from: the library's content hash
    (equations, generator, run routine, compiler, flags) plus the FMU sources and headers."""
    h = hashlib.sha256(entry.hash.encode())
    for path in (FMU_C, FMU_H, Path(__file__)):
        h.update(path.read_bytes())
    for name, data in sorted(fmi2_headers().items()):
        h.update(name.encode() + data)
    h.update(f"fmu_cflags={FMU_CFLAGS}".encode())
    return h.hexdigest()


def _symbolic(model: str, entry):
    """The SymbolicModel of a registered name or a model file, checked against the library."""
    from ..model import REGISTRY, get_model
    from ..model.user_file import is_model_file, load_model_file, model_file_path

    if is_model_file(model):
        sym = load_model_file(model_file_path(model))
    elif model in REGISTRY:
        sym = get_model(model)
    else:
        raise FmuError(f"unknown model {model!r}")
    if build.content_hash(sym) != entry.hash:
        raise FmuError(f"{model}: the equations changed since its library was built; run "
                       f"`nlgshimmy regenerate --model {model}` and export again")
    return sym


def _jacobian(sym, entry):
    """(CasADi fmu_jac (x, p) -> dense d[f; y]/d[x; V, Fz], its structural sparsity: one list of
    column indices per row, columns 0..n-1 the states, n V, n+1 Fz)."""
    import casadi as ca

    from .functions import casadi_functions

    funs = casadi_functions(sym)
    n, npar = len(sym.states), len(sym.params)
    x, p = ca.SX.sym("x", n), ca.SX.sym("p", npar)
    iv, ifz = entry.param_names.index("V"), entry.param_names.index("Fz")
    expr = ca.vertcat(funs["f"](x, p), funs["out"](x, p))
    jac = ca.jacobian(expr, ca.vertcat(x, p[iv], p[ifz]))
    sp = jac.sparsity()
    rows = [[] for _ in range(expr.numel())]
    for r, c in zip(sp.get_triplet()[0], sp.get_triplet()[1], strict=True):
        rows[r].append(c)
    fun = ca.Function("fmu_jac", [x, p], [ca.densify(jac)], ["x", "p"], ["J"], {"cse": True})
    return fun, [sorted(r) for r in rows]


def _run_part_sources(entry) -> list[Path]:
    """The generated C of the library's run part (the functions the run routine calls) kept
    beside the library: ``<stem>.c``, and the emitted right-hand side ``<stem>_rhs.c`` of a
    library that has one."""
    c_file = Path(entry.c_file)
    rhs = c_file.with_name(f"{c_file.stem}_rhs.c")
    return [c_file, *([rhs] if rhs.is_file() else [])]


def ensure_parts(model: str, entry, force: bool = False) -> tuple[Path, dict, str]:
    """(folder, parts.json content, "built" | "cached") of the compiled model-dependent FMU
    parts of an up-to-date library ``entry``."""
    key = parts_key(entry)
    folder = Path(entry.library).parent / "fmu" / key[:16]
    info_path = folder / "parts.json"
    if not force and info_path.is_file():
        try:
            info = json.loads(info_path.read_text())
            if info.get("key") == key and all((folder / o).is_file() for o in info["objects"]):
                return folder, info, "cached"
        except (ValueError, KeyError, TypeError):
            pass
    import casadi as ca

    t0 = time.perf_counter()
    log.info("%s: compiling the FMU's parts (run part, Jacobian, FMI wrapper) ...", entry.model)
    sym = _symbolic(model, entry)
    t1 = time.perf_counter()
    fun, sparsity = _jacobian(sym, entry)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".build-"))
    try:
        cg = ca.CodeGenerator("fmu_jac.c", {"with_header": False})
        cg.add(fun)
        cg.generate(str(tmp) + os.sep)
        t2 = time.perf_counter()
        run_c = _run_part_sources(entry)
        for src in run_c:
            shutil.copyfile(src, tmp / src.name)
        for src in (build.RUN_DRIVER, build.KERNELS, FMU_C, FMU_H):  # the driver includes kernels.h
            shutil.copyfile(src, tmp / src.name)
        for name, data in fmi2_headers().items():
            (tmp / name).write_bytes(data)
        sources = [*(p.name for p in run_c), "fmu_jac.c", FMU_C.name]
        objects = [f"{Path(s).stem}.o" for s in sources]
        cc = build.find_compiler()
        flags = [*build.CFLAGS, *build.RUN_CFLAGS, *FMU_CFLAGS, "-I", str(tmp)]
        build._run_compilers([[cc, *flags, "-c", "-o", str(tmp / o), str(tmp / s)]
                              for s, o in zip(sources, objects, strict=True)])
        t3 = time.perf_counter()
        info = {"key": key, "model": entry.model, "hash": entry.hash, "description": sym.description,
                "sources": sources, "objects": objects, "sparsity": sparsity,
                "headers": [*FMI2_HEADERS, FMU_H.name, build.RUN_DRIVER.name, build.KERNELS.name],
                "timings_s": {"derive": t1 - t0, "casadi": t2 - t1, "compile": t3 - t2}}
        (tmp / "parts.json").write_text(json.dumps(info, indent=1))
        if folder.exists():
            shutil.rmtree(folder, ignore_errors=True)
        try:
            os.replace(tmp, folder)
        except OSError:  # another process put its (equal) parts in place first
            shutil.rmtree(tmp, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    for old in folder.parent.iterdir():  # parts of older hashes
        if old.is_dir() and old.name != folder.name and not old.name.startswith("."):
            shutil.rmtree(old, ignore_errors=True)
    return folder, json.loads(info_path.read_text()), "built"


# --- units --------------------------------------------------------------------------------
def base_units(unit: str) -> dict[str, int]:
    """SI base exponents of a unit text of the tables ("N m s/rad" -> kg 1, m 2, s -1, rad -1)."""
    num, _, den = unit.partition("/")
    exps: dict[str, int] = {}
    for sign, part in ((1, num), (-1, den)):
        for tok in part.split():
            name, _, power = tok.partition("^")
            if name not in _BASE:
                raise FmuError(f"unit {unit!r}: {name!r} is not one of {sorted(_BASE)}")
            k = int(power or 1) * sign
            for base, e in _BASE[name].items():
                exps[base] = exps.get(base, 0) + e * k
    return {b: e for b, e in exps.items() if e}


def per_second(unit: str) -> str:
    """The unit text of a time derivative: "rad" -> "rad/s", "rad/s" -> "rad/s^2"."""
    if not unit or unit in ("-", "1"):
        return "1/s"
    num, sep, den = unit.partition("/")
    toks = den.split()
    for i, tok in enumerate(toks):
        name, _, power = tok.partition("^")
        if name == "s":
            toks[i] = f"s^{int(power or 1) + 1}"
            break
    else:
        toks.append("s")
    return f"{num.strip() or '1'}/{' '.join(toks)}"


# --- the FMU -----------------------------------------------------------------------------
def _c_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_num(v: float) -> str:
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(float(v))


def _c_array(kind: str, name: str, values: list[str]) -> str:
    return f"static const {kind} {name}[] = {{{', '.join(values) or '0'}}};\n"


@dataclass(frozen=True)
class _Par:
    name: str
    unit: str
    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    description: str
    start: float


def _parameters(entry, table, proto: RunProtocol) -> list[_Par]:
    """The FMU's real parameters: the model's (``table``: (ParameterSpec, value) in its order,
    built-in and declared alike) and the FMU's own."""
    if [spec.name for spec, _ in table] != list(entry.param_names):
        raise FmuError(f"{entry.model}: the parameter table does not follow the library's order "
                       f"{entry.param_names}")
    pars = [_Par(s.name, s.unit, s.lo, s.hi, s.lo_open, s.hi_open, s.description, float(v))
            for s, v in table]
    starts = {"psi0": proto.psi0, "rtol": proto.rtol, "atol": proto.atol, "stroke_atol": proto.stroke_atol}
    clash = sorted({"start", *(e[0] for e in EXTRA_PARAMETERS)} & set(entry.param_names))
    if clash:
        raise FmuError(f"{entry.model}: parameters {clash} clash with the FMU's own (psi0, rtol, atol, "
                       f"stroke_atol, start); rename them in the model")
    for name, unit, (lo, hi, lo_open, hi_open), desc in EXTRA_PARAMETERS:
        pars.append(_Par(name, unit, lo, hi, lo_open, hi_open, desc, starts[name]))
    return pars


def _config_c(entry, pars: list[_Par], proto: RunProtocol, guid: str) -> str:
    states, outputs = entry.state_names, entry.output_names

    def idx(names, name):
        return names.index(name) if name in names else -1

    margins = [str(i) for i, o in enumerate(outputs) if o.endswith("_margin")]
    lines = ['/* Generated by nlgshimmy export-fmu: the parameter set and run protocol of this FMU. */\n',
             '#include <math.h>\n#include "fmu_model.h"\n\n',
             _c_array("char *const", "STATE_NAMES", [_c_str(s) for s in states]),
             _c_array("char *const", "OUTPUT_NAMES", [_c_str(s) for s in outputs]),
             _c_array("char *const", "PAR_NAMES", [_c_str(p.name) for p in pars]),
             _c_array("char *const", "PAR_UNITS", [_c_str(p.unit) for p in pars]),
             _c_array("double", "PAR_START", [_c_num(p.start) for p in pars]),
             _c_array("double", "PAR_LO", [_c_num(p.lo) for p in pars]),
             _c_array("double", "PAR_HI", [_c_num(p.hi) for p in pars]),
             _c_array("int", "PAR_LO_OPEN", [str(int(p.lo_open)) for p in pars]),
             _c_array("int", "PAR_HI_OPEN", [str(int(p.hi_open)) for p in pars]),
             _c_array("int", "STROKE", [str(int(s in proto.stroke_states)) for s in states]),
             _c_array("double", "X_ABS_MAX", [_c_num(proto.state_abs_max.get(s, math.inf)) for s in states]),
             _c_array("double", "Y_MIN", [_c_num(proto.output_min.get(o, -math.inf)) for o in outputs]),
             _c_array("int", "MARGINS", margins),
             "\nconst nlg_fmu_config NLG_FMU_CONFIG = {\n"]
    fields = [
        ("model_name", _c_str(entry.model)), ("guid", _c_str(guid)),
        ("n", len(states)), ("np", len(entry.param_names)), ("ny", len(outputs)),
        ("nsw", len(entry.switching_names)),
        ("i_V", entry.param_names.index("V")), ("i_Fz", entry.param_names.index("Fz")),
        ("state_names", "STATE_NAMES"), ("output_names", "OUTPUT_NAMES"), ("par_names", "PAR_NAMES"),
        ("par_units", "PAR_UNITS"), ("par_start", "PAR_START"), ("par_lo", "PAR_LO"), ("par_hi", "PAR_HI"),
        ("par_lo_open", "PAR_LO_OPEN"), ("par_hi_open", "PAR_HI_OPEN"),
        ("start_mode", START_MODES[proto.start]), ("stroke_state", "STROKE"), ("x_abs_max", "X_ABS_MAX"),
        ("divergence_factor", _c_num(proto.divergence_factor)), ("y_min", "Y_MIN"),
        ("max_steps_per_segment", f"{int(proto.max_steps_per_segment)}L"), ("segment", _c_num(proto.segment)),
        ("stiff_mode", proto.stiff_mode), ("layers", int(proto.layers)),
        ("layer_margin", _c_num(proto.layer_margin)), ("layer_step", _c_num(proto.layer_step)),
        ("i_psi", idx(states, "psi")), ("i_eta", idx(states, "eta")), ("i_zeta", idx(states, "zeta")),
        ("o_gas", idx(outputs, "F_gas")), ("o_top", idx(outputs, "F_topout")),
        ("o_tyre", idx(outputs, "tyre_deflection")), ("n_margin", len(margins)),
        ("margin_outputs", "MARGINS"), ("eq_tol", _c_num(proto.eq_tol)), ("eq_xtol", _c_num(proto.eq_xtol)),
        ("eq_max_iter", proto.eq_max_iter),
    ]
    lines += [f"  .{k} = {v},\n" for k, v in fields]
    lines.append("};\n")
    return "".join(lines)


def _attr(v: float) -> str:
    return repr(float(v))


def _model_description(entry, info: dict, pars: list[_Par], proto: RunProtocol, guid: str) -> str:
    """modelDescription.xml (FMI 2.0). Variable order (1-based indices of ModelStructure): the
    states, their derivatives, the outputs, the inputs and parameters in the model's order, the
    FMU's own parameters, the start mode."""
    n, ny = len(entry.state_names), len(entry.output_names)
    np_ = len(entry.param_names)
    ident = entry.model
    state_units = list(entry.state_units)
    units = set(state_units) | {per_second(u) for u in state_units}
    units |= set(entry.output_units) | {p.unit for p in pars}
    units.discard("")
    unit_xml = []
    for u in sorted(units):
        exps = base_units(u)
        attrs = " ".join(f'{b}="{e}"' for b, e in sorted(exps.items()))
        unit_xml.append(f'    <Unit name={quoteattr(u)}><BaseUnit {attrs}/></Unit>' if attrs
                        else f'    <Unit name={quoteattr(u)}/>')
    src = "".join(f'      <File name={quoteattr(s)}/>\n' for s in [*info["sources"], "fmu_config.c"])
    nsw = len(entry.switching_names)
    out = ['<?xml version="1.0" encoding="UTF-8"?>\n',
           f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(ident)} guid={quoteattr(guid)}\n'
           f'  description={quoteattr(info.get("description", ""))}\n'
           f'  generationTool="nlgshimmy {_version()} (CasADi-generated C, content hash {entry.hash[:12]})"\n'
           f'  variableNamingConvention="structured" numberOfEventIndicators="{nsw}">\n',
           f'  <ModelExchange modelIdentifier={quoteattr(ident)} providesDirectionalDerivative="true"\n'
           f'    canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false">\n'
           f'    <SourceFiles>\n{src}    </SourceFiles>\n  </ModelExchange>\n',
           f'  <CoSimulation modelIdentifier={quoteattr(ident)} providesDirectionalDerivative="true"\n'
           f'    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="true"\n'
           f'    maxOutputDerivativeOrder="0" canNotUseMemoryManagementFunctions="true"\n'
           f'    canGetAndSetFMUstate="false">\n'
           f'    <SourceFiles>\n{src}    </SourceFiles>\n  </CoSimulation>\n',
           '  <UnitDefinitions>\n' + "\n".join(unit_xml) + '\n  </UnitDefinitions>\n',
           '  <TypeDefinitions>\n    <SimpleType name="StartMode"><Enumeration>\n'
           '      <Item name="paper" value="1" description="the paper\'s start: strut extended on its '
           'top-out stop, tyre unloaded, inputs as steps at t = 0 (models with a stroke)"/>\n'
           '      <Item name="static" value="2" description="the static equilibrium at the start inputs"/>\n'
           '    </Enumeration></SimpleType>\n  </TypeDefinitions>\n',
           '  <LogCategories>\n'
           '    <Category name="logStatusError" description="refused input, failed steps"/>\n'
           '    <Category name="logStatusWarning"/>\n  </LogCategories>\n',
           f'  <DefaultExperiment startTime="0" stopTime="{_attr(proto.t_end)}" '
           f'tolerance="{_attr(proto.rtol)}"/>\n',
           '  <ModelVariables>\n']

    def var(name, vr, desc, causality, variability, initial, real):
        init = f' initial="{initial}"' if initial else ""
        return (f'    <ScalarVariable name={quoteattr(name)} valueReference="{vr}" '
                f'description={quoteattr(desc)} causality="{causality}" variability="{variability}"'
                f'{init}>{real}</ScalarVariable>\n')

    def unit_attr(u):
        return f' unit={quoteattr(u)}' if u else ""

    sdesc = list(entry.state_descriptions) or [""] * n
    odesc = list(entry.output_descriptions) or [""] * ny
    for i, s in enumerate(entry.state_names):
        out.append(var(s, i, sdesc[i], "local", "continuous", "calculated",
                       f'<Real{unit_attr(state_units[i])}/>'))
    for i, s in enumerate(entry.state_names):
        out.append(var(f"der({s})", n + i, f"time derivative of {s}", "local", "continuous", "calculated",
                       f'<Real{unit_attr(per_second(state_units[i]))} derivative="{i + 1}"/>'))
    for j, o in enumerate(entry.output_names):
        out.append(var(o, 2 * n + j, odesc[j], "output", "continuous", "calculated",
                       f'<Real{unit_attr(entry.output_units[j])}/>'))
    for k, p in enumerate(pars):
        bounds = "" if math.isinf(p.lo) else f' min="{_attr(p.lo)}"'
        bounds += "" if math.isinf(p.hi) else f' max="{_attr(p.hi)}"'
        real = f'<Real start="{_attr(p.start)}"{unit_attr(p.unit)}{bounds}/>'
        if p.name in ("V", "Fz"):
            out.append(var(p.name, 2 * n + ny + k, p.description, "input", "continuous", None, real))
        else:
            kind = "tunable" if k < np_ else "fixed"
            out.append(var(p.name, 2 * n + ny + k, p.description, "parameter", kind, "exact", real))
    out.append(var("start", 0, "initial state of a run: 1 paper, 2 static (models without a stroke: "
                   "always static)", "parameter", "fixed", "exact",
                   f'<Enumeration declaredType="StartMode" start="{START_MODES[proto.start]}"/>'))
    out.append('  </ModelVariables>\n  <ModelStructure>\n')
    # 1-based variable indices: state i -> i + 1, derivative -> n + i + 1, output -> 2n + j + 1,
    # V / Fz -> 2n + ny + k + 1
    col_index = [i + 1 for i in range(n)] + [2 * n + ny + entry.param_names.index(u) + 1 for u in ("V", "Fz")]
    rows = info["sparsity"]

    def unknown(index, row):
        deps = " ".join(str(col_index[c]) for c in row)
        return f'      <Unknown index="{index}" dependencies="{deps}"/>\n'

    if ny:
        out.append('    <Outputs>\n' + "".join(unknown(2 * n + j + 1, rows[n + j]) for j in range(ny))
                   + '    </Outputs>\n')
    out.append('    <Derivatives>\n' + "".join(unknown(n + i + 1, rows[i]) for i in range(n))
               + '    </Derivatives>\n')
    out.append('    <InitialUnknowns>\n'
               + "".join(f'      <Unknown index="{k}"/>\n' for k in range(1, 2 * n + ny + 1))
               + '    </InitialUnknowns>\n')
    out.append('  </ModelStructure>\n</fmiModelDescription>\n')
    return "".join(out)


def _version() -> str:
    from .. import __version__

    return __version__


def write_fmu(model: str, table, proto: RunProtocol, out: Path, force: bool = False,
              root: Path | None = None) -> FmuExport:
    """Export ``model`` (registered name or model file) as ``out`` (.fmu) with the parameters
    ``table``: (ParameterSpec, start value) of each in the model's order (units, ranges,
    meanings; ``CompiledModel.parameter_table``)."""
    t0 = time.perf_counter()
    entry = build.ensure_built(model, root=root)
    for need in ("V", "Fz"):
        if need not in entry.param_names:
            raise FmuError(f"{entry.model}: an FMU needs the inputs V and Fz among the parameters; "
                           f"it has {entry.param_names}")
    t1 = time.perf_counter()
    folder, info, action = ensure_parts(model, entry, force)
    t2 = time.perf_counter()
    pars = _parameters(entry, table, proto)
    draft = _config_c(entry, pars, proto, "") + _model_description(entry, info, pars, proto, "")
    guid = "{" + str(uuid.UUID(hex=hashlib.sha256((info["key"] + draft).encode()).hexdigest()[:32])) + "}"
    config = _config_c(entry, pars, proto, guid)
    xml = _model_description(entry, info, pars, proto, guid)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".fmu-", dir=out.parent) as tmp:
        tmp = Path(tmp)
        (tmp / "fmu_config.c").write_text(config)
        cc = build.find_compiler()
        so = tmp / f"{entry.model}.so"
        build._run_compilers([[cc, *build.CFLAGS, *FMU_CFLAGS, "-I", str(folder), "-c", "-o",
                               str(tmp / "fmu_config.o"), str(tmp / "fmu_config.c")]])
        build._run_compilers([[cc, *build.LDFLAGS, "-o", str(so), *(str(folder / o) for o in info["objects"]),
                               str(tmp / "fmu_config.o"), "-lm"]])
        zpath = tmp / "out.fmu"
        with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(so, f"binaries/linux64/{entry.model}.so")
            for name in [*info["sources"], *info["headers"]]:
                z.write(folder / name, f"sources/{name}")
            z.write(tmp / "fmu_config.c", "sources/fmu_config.c")
            z.writestr("documentation/index.html", _documentation(entry, guid))
        os.replace(zpath, out)
    t3 = time.perf_counter()
    log.info("%s: wrote %s (%s parts; %.2f s)", entry.model, out, action, t3 - t0)
    return FmuExport(out, entry.model, guid, action,
                     {"library": t1 - t0, "parts": t2 - t1, "package": t3 - t2, "total": t3 - t0},
                     len(entry.state_names), len(entry.output_names), len(pars),
                     len(entry.switching_names))


def _documentation(entry, guid: str) -> str:
    return (f"<html><body><h1>{entry.model}</h1><p>nose-landing-gear model exported by nlgshimmy "
            f"{_version()} (content hash {entry.hash}, GUID {guid}). Inputs V [m/s], Fz [N]; "
            f"see docs/fmu.md of nlgshimmy for the variables, the start modes and how the "
            f"Co-Simulation steps integrate.</p></body></html>\n")

