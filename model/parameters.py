"""Parameter specifications and parameter sets (pure Python: no sympy, no numpy).

Every model belongs to a parameter *family* (``nlg`` for the nose-gear models of the
seed paper, ``somieski`` for Somieski's 1997 textbook model). A family is a table of
:class:`ParameterSpec`: name (the paper's symbol in ASCII), description, SI unit and
valid range. A :class:`ParameterSet` holds one value for every parameter of a family;
sets are read from TOML files (``model/params/<name>.toml`` ships the baselines) and can
be overridden value by value (``--set name=value`` on the command line).

Errors always name the offending parameter and its valid range.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

#: standard gravity [m/s^2] (airframe mass = airframe_mass_ratio * Fz / STANDARD_GRAVITY)
STANDARD_GRAVITY = 9.80665

PARAMS_DIR = Path(__file__).parent / "params"


class ParameterError(ValueError):
    """Raised on an unknown parameter, an out-of-range value or a malformed file."""


def did_you_mean(unknown: Iterable[str], known: Iterable[str]) -> str:
    """" (did you mean 'mu'?)" for the names in ``unknown`` close to one in ``known`` (a typo
    in --set or a parameter file), else ''."""
    known = list(known)
    hints = [(u, m[0]) for u in unknown if (m := difflib.get_close_matches(u, known, n=1))]
    if not hints:
        return ""
    if len(hints) == 1:
        return f" (did you mean {hints[0][1]!r}?)"
    return " (did you mean " + ", ".join(f"{m!r} for {u!r}" for u, m in hints) + "?)"


@dataclass(frozen=True)
class ParameterSpec:
    """One physical parameter: symbol, meaning, SI unit and valid (closed/open) range."""

    name: str
    description: str
    unit: str
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def range_text(self) -> str:
        left = "(" if self.lo_open or self.lo == -math.inf else "["
        right = ")" if self.hi_open or self.hi == math.inf else "]"
        return f"{left}{self.lo:g}, {self.hi:g}{right} {self.unit}".rstrip()

    def check(self, value: float) -> float:
        """Return ``value`` as float or raise :class:`ParameterError` naming the range."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterError(
                f"parameter {self.name!r}: value {value!r} is not a number "
                f"(valid range {self.range_text()})"
            ) from None
        if not math.isfinite(v):
            raise ParameterError(f"parameter {self.name!r}: value {v} is not finite")
        below = v < self.lo or (self.lo_open and v == self.lo)
        above = v > self.hi or (self.hi_open and v == self.hi)
        if below or above:
            what = f" ({self.description})" if self.description else ""
            raise ParameterError(
                f"parameter {self.name!r}{what} = {v:g} is outside its "
                f"valid range {self.range_text()}"
            )
        return v


def _p(name, description, unit, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
    return ParameterSpec(name, description, unit, lo, hi, lo_open, hi_open)


_POS = dict(lo=0.0, lo_open=True)  # strictly positive
_NONNEG = dict(lo=0.0)

#: Parameters of the seed paper's nose-gear models (Table 1 plus what docs/model.md adds).
NLG_SPECS: tuple[ParameterSpec, ...] = (
    # inputs
    _p("V", "forward velocity (tread damping c_lambda/V needs V > 0)", "m/s", 0.0, 400.0,
       lo_open=True),
    _p("Fz", "vertical force from the airframe", "N", 0.0, 1e7),
    # structure
    _p("lg0", "gear length along the strut axis, attachment to ground, neutral state", "m",
       **_POS),
    _p("phi", "rake angle (strut bottom forward of its top)", "rad", -0.7, 0.7),
    _p("e", "caster (trail) length, perpendicular to the strut axis", "m", -1.0, 1.0),
    _p("Iz", "strut moment of inertia about the strut axis", "kg m^2", **_POS),
    _p("Ix", "strut moment of inertia about the roll axis", "kg m^2", **_POS),
    _p("Iy", "strut moment of inertia about the pitch axis", "kg m^2", **_POS),
    _p("k_psi", "torsional stiffness of the strut", "N m/rad", **_NONNEG),
    _p("k_delta", "lateral stiffness of the strut", "N m/rad", **_NONNEG),
    _p("k_beta", "longitudinal stiffness of the strut", "N m/rad", **_NONNEG),
    _p("c_psi", "torsional damping of the strut", "N m s/rad", **_NONNEG),
    _p("c_delta", "lateral damping of the strut", "N m s/rad", **_NONNEG),
    _p("c_beta", "longitudinal damping of the strut", "N m s/rad", **_NONNEG),
    # tyre
    _p("R", "wheel radius", "m", **_POS),
    _p("L", "tyre relaxation length", "m", **_POS),
    _p("h", "tyre contact-patch (half) length used in eq. (4)", "m", **_NONNEG),
    _p("k_alpha", "self-aligning moment coefficient", "m/rad", **_NONNEG),
    _p("alpha_m", "slip-angle limit of the self-aligning moment", "rad", 0.0, math.pi / 2,
       lo_open=True),
    _p("k_lambda", "restoring (lateral) force coefficient", "1/rad", **_NONNEG),
    _p("c_lambda", "tread damping coefficient", "N m^2/rad", **_NONNEG),
    # shock absorber
    _p("F0", "gas-spring pre-stress force", "N", **_POS),
    _p("eta_m", "maximum stroke (gas length)", "m", **_POS),
    _p("n", "polytropic coefficient", "-", **_POS),
    _p("c_k", "correction factor of the polytropic coefficient", "-", **_POS),
    _p("d", "oleo quadratic (orifice) damping coefficient", "N s^2/m^2", **_NONNEG),
    _p("r_p", "piston radius", "m", **_POS),
    _p("F_s", "oleo pressure-seal force", "N", **_NONNEG),
    _p("mu", "oleo bearing dry-friction coefficient", "-", **_NONNEG),
    # 9th-order model: not in the seed's Table 1 (choices documented in docs/ninth_order.md)
    _p("m_u", "unsprung mass moved by the stroke eta (piston, axle, wheel, tyre)", "kg",
       **_POS),
    _p("l_u", "distance from P_T along the strut axis to the unsprung mass at eta = 0", "m",
       **_POS),
    _p("l_b", "distance from P_T along the strut axis to the lower (gland) bearing", "m",
       **_POS),
    _p("b0", "spacing of the two strut bearings at eta = 0 (grows as b0 + eta)", "m",
       **_POS),
    _p("v_eps", "velocity scale regularizing the Coulomb torque at zero relative rate",
       "m/s", lo=0.0, hi=1.0, lo_open=True),
    _p("N_eps", "force scale regularizing the bearing reaction magnitudes", "N",
       lo=0.0, hi=1e4, lo_open=True),
    _p("tyre_scale", "force scale factor applied to the tyre vertical curve data file", "-",
       **_POS),
    _p("k_topout", "stiffness of the top-out stop (strut fully extended, eta < 0)", "N/m",
       **_POS),
    # airframe-loaded 9th-order models (nonlinear9 / coulomb9): not in the seed either
    _p("airframe_mass_ratio", "airframe mass heaving with P_T, in units of Fz / g "
       "(1: the mass whose weight is the nose-gear load Fz), added to airframe_mass", "-",
       lo=0.0, hi=100.0),
    _p("airframe_mass", "fixed part of the airframe mass heaving with P_T (m_a = airframe_mass + "
       "airframe_mass_ratio * Fz / g; a run with a time-varying Fz freezes the Fz part, see "
       "docs/ninth_order.md)", "kg", lo=0.0, hi=1e6),
    _p("tyre_damping_ratio", "damping ratio of the tyre's vertical damping on the heave of the "
       "airframe mass (hysteretic: loss factor / 2; applied as c_t = 2 ratio sqrt(k_t m_a), "
       "docs/ninth_order.md); 0: no tyre damping", "-", lo=0.0, hi=1.0),
    _p("axial_friction", "share of the axial bearing friction F_a of eq. (15) applied to the "
       "stroke (0: the paper's Case 4, torque only; 1: full eq. 15)", "-", lo=0.0, hi=1.0),
)

#: Somieski (1997) 3rd-order nose-gear model, in his sign convention.
SOMIESKI_SPECS: tuple[ParameterSpec, ...] = (
    _p("V", "forward velocity", "m/s", 0.0, 400.0, lo_open=True),
    _p("a", "half contact length", "m", **_NONNEG),
    _p("e", "caster length", "m", -1.0, 1.0),
    _p("Iz", "moment of inertia about the swivel axis", "kg m^2", **_POS),
    _p("Fz", "vertical force", "N", **_NONNEG),
    _p("c", "torsional spring (enters the right-hand side; stable for c < 0)", "N m/rad"),
    _p("cF_alpha", "cornering-force derivative per unit Fz", "1/rad"),
    _p("cM_alpha", "aligning-moment derivative per unit Fz", "m/rad"),
    _p("k", "torsional damping (enters the right-hand side; damping for k < 0)", "N m s/rad"),
    _p("kappa", "tread-width damping moment constant", "N m^2/rad"),
    _p("sigma", "relaxation length", "m", **_POS),
)

FAMILIES: dict[str, tuple[ParameterSpec, ...]] = {"nlg": NLG_SPECS, "somieski": SOMIESKI_SPECS}


def specs_of(family: str) -> dict[str, ParameterSpec]:
    """Name -> spec table of a parameter family."""
    try:
        return {s.name: s for s in FAMILIES[family]}
    except KeyError:
        hint = (" (a model's own family: it is known once its model is loaded, e.g. with "
                "--model FILE.py)" if "+" in str(family) else "")
        raise ParameterError(
            f"unknown parameter family {family!r}; known: {sorted(FAMILIES)}{hint}"
        ) from None


def register_family(family: str, specs: Iterable[ParameterSpec]) -> None:
    """Add (or replace) a parameter family; for user model variants."""
    FAMILIES[family] = tuple(specs)


@dataclass(frozen=True)
class ParameterSet:
    """A complete, validated value for every parameter of a family (SI units)."""

    family: str
    values: Mapping[str, float]
    name: str = "custom"
    source: str = ""
    _specs: Mapping[str, ParameterSpec] = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        specs = specs_of(self.family)
        object.__setattr__(self, "_specs", specs)
        unknown = sorted(set(self.values) - set(specs))
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {unknown} for family {self.family!r}"
                f"{did_you_mean(unknown, specs)}; known: {list(specs)}"
            )
        missing = [n for n in specs if n not in self.values]
        if missing:
            raise ParameterError(
                f"parameter set {self.name!r} lacks {missing} (family {self.family!r})"
            )
        checked = {n: specs[n].check(self.values[n]) for n in specs}
        object.__setattr__(self, "values", checked)

    def __getitem__(self, name: str) -> float:
        try:
            return self.values[name]
        except KeyError:
            raise ParameterError(
                f"unknown parameter {name!r}{did_you_mean([name], self.values)}; "
                f"known: {list(self.values)}"
            ) from None

    @property
    def specs(self) -> Mapping[str, ParameterSpec]:
        return self._specs

    def with_values(self, **overrides: float) -> ParameterSet:
        """A copy with some values replaced (each validated)."""
        unknown = sorted(set(overrides) - set(self.values))
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {unknown} for family {self.family!r}"
                f"{did_you_mean(unknown, self.values)}; known: {list(self.values)}"
            )
        vals = dict(self.values)
        vals.update({k: float(self._specs[k].check(v)) for k, v in overrides.items()})
        return ParameterSet(self.family, vals, name=self.name + "*", source=self.source)

    def vector(self, names: Iterable[str]) -> list[float]:
        """Values in the order ``names`` (a model's parameter order)."""
        return [self[n] for n in names]

    def to_toml(self) -> str:
        """TOML text that :func:`load_parameter_set` reads back exactly."""
        lines = [f'name = "{self.name}"', f'family = "{self.family}"', "", "[parameters]"]
        lines += [f"{k} = {float(v)!r}" for k, v in self.values.items()]
        return "\n".join(lines) + "\n"


def builtin_sets() -> list[str]:
    """Names of the parameter sets shipped in ``model/params``."""
    return sorted(p.stem for p in PARAMS_DIR.glob("*.toml"))


def _read_toml(path: Path) -> dict:
    if path.is_dir():
        raise ParameterError(f"parameter file {str(path)!r} is a folder; give a TOML file "
                             f"(or a built-in set: {builtin_sets()})")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"parameter file {str(path)!r} does not exist") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"parameter file {str(path)!r} is not UTF-8 text (TOML must be UTF-8): "
                             f"byte {exc.object[exc.start:exc.start + 1]!r} at offset {exc.start}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"parameter file {str(path)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ParameterError(f"parameter file {str(path)!r} cannot be read: "
                             f"{exc.strerror or type(exc).__name__}") from None


def load_parameter_set(name_or_path: str | Path, _depth: int = 0, *,
                       family: str | None = None) -> ParameterSet:
    """Load a built-in set by name (e.g. ``"seed-table1"``) or a TOML file by path.

    ``family``: the family of the model the set is for. A set of that family's base (a model
    that declares parameters of its own on top of a built-in family, see
    :mod:`.own_parameters`) is completed with the declared baseline values, and its file may
    set the declared parameters.

    File layout::

        name = "my-gear"          # optional
        family = "nlg"            # optional if `base` is given
        base = "seed-table1"      # optional: values not listed come from this set
        [parameters]
        k_psi = 4.0e5

    ``base`` is a built-in set name or a TOML file; a relative file path is resolved against
    the folder of the file that names it (not the current folder). Values are SI numbers; a
    string or table where a number belongs is an error.
    """
    if _depth > 8:
        raise ParameterError("parameter file 'base' chain is too deep (cycle?)")
    text = str(name_or_path)
    path = Path(text)
    if not (path.suffix == ".toml" or path.exists()):
        path = PARAMS_DIR / f"{text}.toml"
        if not path.exists():
            raise ParameterError(
                f"unknown parameter set {text!r}: not a file and not one of {builtin_sets()}"
            )
    data = _read_toml(path)
    extra = sorted(set(data) - {"name", "family", "base", "description", "parameters"})
    if extra:
        raise ParameterError(f"{path}: unexpected top-level key(s) {extra}")
    params = data.get("parameters", {})
    if not isinstance(params, dict):
        raise ParameterError(f"{path}: [parameters] must be a table of name = number")
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ParameterError(f"{path}: parameter {k!r} = {v!r} is not a number")
    base = data.get("base")
    if base is not None:
        if not isinstance(base, str):
            raise ParameterError(f"{path}: base = {base!r} must be a set name or a file path (a string)")
        base_path = Path(base).expanduser()
        beside = path.parent / base_path  # a relative file path: relative to this file's folder
        if base_path.is_absolute():
            base = str(base_path)  # with ~ expanded
        elif base_path.suffix == ".toml" or beside.exists():
            base = str(beside)
        base_set = load_parameter_set(base, _depth + 1, family=family)
        own = data.get("family", base_set.family)
        if _for_family(own, family) != _for_family(base_set.family, family):
            raise ParameterError(f"{path}: family {own!r} differs from base's")
        file_family, values = base_set.family, {**base_set.values, **params}
    else:
        file_family = data.get("family")
        if file_family is None:
            raise ParameterError(f"{path}: give `family = ...` or `base = ...`")
        values = dict(params)
    target = _for_family(file_family, family)
    if target != file_family:  # a base-family set for a model with parameters of its own
        from .own_parameters import with_own_values

        values = with_own_values(values, target)
    return ParameterSet(target, values, name=data.get("name", path.stem), source=str(path))


def _for_family(file_family: str, family: str | None) -> str:
    """``family`` if ``file_family`` is its base (a model's own family), else ``file_family``."""
    if family is None or file_family == family:
        return file_family
    from .own_parameters import base_of

    return family if base_of(family) == file_family else file_family


def parse_assignments(items: Iterable[str]) -> dict[str, float]:
    """Parse ``["k_psi=4e5", "phi=0.2"]`` (the CLI's ``--set``) into a dict."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(f"--set expects name=value, got {item!r}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ParameterError(f"--set {name}: {value!r} is not a number") from None
    return out


#: columns of :func:`parameter_rows` (the ``nlgshimmy params`` table)
PARAMETER_COLUMNS = ("name", "value", "unit", "valid range", "meaning")


def parameter_rows(pset: ParameterSet, names: Iterable[str] | None = None) -> list[dict[str, str]]:
    """One row per parameter of ``pset`` (or of ``names``, e.g. a model's parameters, in that
    order): name, value (SI, ``repr`` precision), unit, valid range and meaning."""
    rows = []
    for name in (list(names) if names is not None else list(pset.values)):
        spec = pset.specs[name] if name in pset.specs else None
        if spec is None:
            raise ParameterError(f"parameter {name!r} is not in family {pset.family!r}")
        rows.append({"name": name, "value": f"{pset[name]:.10g}", "unit": spec.unit,
                     "valid range": spec.range_text().removesuffix(spec.unit).strip(),
                     "meaning": spec.description})
    return rows
