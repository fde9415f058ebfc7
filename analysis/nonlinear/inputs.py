"""Time-varying inputs of a run: a piecewise-linear parameter schedule (V, Fz, ...).

The paper applies its inputs V and Fz as steps and names transient ground operations with
time-varying inputs as the next step. An :class:`InputSchedule` holds knot times ``t`` [k]
(s, strictly increasing), parameter ``names`` (any parameter of the model, e.g. ``V``,
``Fz``) and ``values`` [k, m] (SI units of those parameters). Between knots each parameter
is linear in time; before the first and after the last knot it is held constant.

:class:`ScheduleStepper` integrates a compiled model under a schedule exactly: the run is cut
at every knot and, on each piece [a, b], CVODES integrates
``x_dot = f(x, p_a + (t - a) (p_b - p_a) / (b - a))`` through an MX wrapper of the
compiled ``dae`` (whose generated Jacobian CasADi differentiates through). The parameter is
therefore linear in time inside CVODES' own error control, not piecewise constant.

:func:`landing_rollout` makes the shipped synthetic landing roll-out
(``model/data/rollout_example.csv``, see docs/simulation.md "Time-varying inputs").
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...model.parameters import STANDARD_GRAVITY

#: accepted names of the time column
TIME_COLUMNS = ("t", "time")
#: the paper's inputs: the columns a ground-run file must have
REQUIRED_INPUTS = ("V", "Fz")
#: the shipped synthetic landing roll-out (made by :func:`landing_rollout`)
ROLLOUT_EXAMPLE = Path(__file__).resolve().parents[2] / "model" / "data" / "rollout_example.csv"

_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")


class InputError(ValueError):
    """A bad input schedule or input file (the message names the column or row)."""


@dataclass(frozen=True, eq=False)
class InputSchedule:
    """Piecewise-linear parameter schedule: ``t`` [k] s, ``names`` (m), ``values`` [k, m] SI.

    ``at(t)`` interpolates linearly between knots and holds the first / last row outside.
    """

    t: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=float).reshape(-1)
        names = tuple(str(n) for n in self.names)
        values = np.array(self.values, dtype=float)
        if values.ndim == 1 and len(names) == 1:
            values = values[:, None]
        if values.shape != (t.size, len(names)):
            raise InputError(f"input values have shape {values.shape}, need (len(t), len(names)) = "
                             f"({t.size}, {len(names)})")
        if not names:
            raise InputError("an input schedule needs at least one parameter name")
        if len(set(names)) != len(names):
            raise InputError(f"input names repeat: {list(names)}")
        if t.size < 1:
            raise InputError("an input schedule needs at least one knot time")
        if not np.all(np.isfinite(t)):
            raise InputError(f"input knot {int(np.argmin(np.isfinite(t)))}: t is not finite")
        bad = np.nonzero(np.diff(t) <= 0)[0]
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(f"input knot {i}: t = {t[i]:g} s is not after t = {t[i - 1]:g} s "
                             f"(t must increase strictly)")
        if not np.all(np.isfinite(values)):
            i, j = (int(v[0]) for v in np.nonzero(~np.isfinite(values)))
            raise InputError(f"input knot {i}: {names[j]} = {values[i, j]} is not finite")
        t.setflags(write=False)
        values.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "values", values)

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def constant(cls, names: Sequence[str], values: Sequence[float], t_end: float) -> InputSchedule:
        """The step inputs of the paper as a schedule: ``values`` held over [0, t_end] s."""
        if not (t_end > 0 and math.isfinite(t_end)):
            raise InputError(f"t_end = {t_end!r} is outside its valid range (0, inf) s")
        row = np.asarray(values, dtype=float).reshape(1, -1)
        return cls(np.array([0.0, float(t_end)]), tuple(names), np.repeat(row, 2, axis=0))

    @classmethod
    def from_csv(cls, path: str | Path, required: Sequence[str] = REQUIRED_INPUTS,
                 family: str | None = "nlg") -> InputSchedule:
        """Read a CSV file: a header ``t [s], V [m/s], Fz [N]`` (units optional; a unit that is
        given must be the parameter's SI unit), then one row of numbers per knot.

        Blank lines and lines starting with ``#`` are skipped. ``required`` columns must be
        present; other columns must be parameters of ``family`` (checked against their valid
        ranges row by row, e.g. V > 0). Every error names the file and the column or row.
        """
        path = Path(path)
        try:
            text = path.read_bytes().decode("utf-8-sig")
        except FileNotFoundError:
            raise InputError(f"input file {path}: does not exist") from None
        except IsADirectoryError:
            raise InputError(f"input file {path}: is a directory, not a CSV file") from None
        except UnicodeDecodeError as exc:
            raise InputError(f"input file {path}: not UTF-8 text (byte {exc.start})") from None
        except OSError as exc:
            raise InputError(f"input file {path}: cannot be read ({exc.strerror})") from None
        lines = [(i + 1, row) for i, row in enumerate(csv.reader(io.StringIO(text)))
                 if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")]
        if not lines:
            raise InputError(f"input file {path}: empty (needs a header line and at least 2 rows)")
        (_, header), rows = lines[0], lines[1:]
        specs = _specs(family)
        names, columns = _parse_header(path, header, specs)
        t_col = next((i for i, n in enumerate(names) if n in TIME_COLUMNS), None)
        if t_col is None:
            raise InputError(f"input file {path}: no time column (header {', '.join(header)}; "
                             f"need one of {', '.join(TIME_COLUMNS)} [s])")
        missing = [r for r in required if r not in names]
        if missing:
            raise InputError(f"input file {path}: missing column(s) {', '.join(missing)} (header "
                             f"{', '.join(h.strip() for h in header)}; need t [s], "
                             f"{', '.join(f'{r} [{_unit(r, specs)}]' for r in required)})")
        if len(rows) < 2:
            raise InputError(f"input file {path}: {len(rows)} data row(s); needs at least 2 "
                             f"(a start and an end time)")
        table = np.empty((len(rows), len(names)))
        for k, (line, row) in enumerate(rows):
            if len(row) != len(names):
                raise InputError(f"input file {path}, row {line}: {len(row)} field(s), the header "
                                 f"has {len(names)}")
            for j, cell in enumerate(row):
                try:
                    v = float(cell)
                except ValueError:
                    raise InputError(f"input file {path}, row {line}, column {columns[j]}: "
                                     f"{cell.strip()!r} is not a number") from None
                if not math.isfinite(v):
                    raise InputError(f"input file {path}, row {line}, column {columns[j]}: "
                                     f"{cell.strip()} is not a finite number")
                table[k, j] = v
        t = table[:, t_col]
        for k in range(1, len(rows)):
            if not t[k] > t[k - 1]:
                raise InputError(f"input file {path}, row {rows[k][0]}, column {columns[t_col]}: "
                                 f"t = {t[k]:g} s is not after the previous row's t = {t[k - 1]:g} s "
                                 f"(t must increase strictly)")
        keep = [j for j in range(len(names)) if j != t_col]
        sched = cls(t, tuple(names[j] for j in keep), table[:, keep])
        sched.check_ranges(specs, rows=[line for line, _ in rows], where=f"input file {path}, ")
        return sched

    def to_csv(self, path: str | Path, comment: str = "", family: str | None = "nlg") -> Path:
        """Write the schedule in the format :meth:`from_csv` reads (``name [unit]`` header)."""
        specs = _specs(family)
        path = Path(path)
        head = ",".join(["t [s]", *(f"{n} [{_unit(n, specs)}]" if _unit(n, specs) else n
                                    for n in self.names)])
        lines = [f"# {c}" if c else "#" for c in comment.splitlines()] if comment else []
        lines.append(head)
        lines += [",".join(f"{v:.10g}" for v in (t, *row)) for t, row in zip(self.t, self.values,
                                                                              strict=True)]
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return path

    # --- evaluation -----------------------------------------------------------------------
    @property
    def t_end(self) -> float:
        """The last knot time [s] (a run under this schedule ends here by default)."""
        return float(self.t[-1])

    def at(self, t: float | np.ndarray) -> np.ndarray:
        """Values at time(s) ``t`` [s]: [m] for a scalar, [len(t), m] for an array."""
        tt = np.asarray(t, dtype=float)
        out = np.stack([np.interp(tt, self.t, self.values[:, j]) for j in range(len(self.names))],
                       axis=-1)
        return out

    def column(self, name: str) -> np.ndarray:
        """The knot values [k] of input ``name``."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"input schedule has no {name!r}; it has {list(self.names)}") from None

    def check_ranges(self, specs: dict | None, rows: Sequence[int] | None = None,
                     where: str = "") -> None:
        """InputError naming the row (file line, or knot index) of the first value outside its
        parameter's valid range; ``specs`` name -> ParameterSpec (None: no check)."""
        if not specs:
            return
        for j, name in enumerate(self.names):
            spec = specs[name]
            for k, v in enumerate(self.values[:, j]):
                try:
                    spec.check(v)
                except ValueError:
                    row = f"row {rows[k]}" if rows is not None else f"knot {k}"
                    raise InputError(f"{where}{row} (t = {self.t[k]:g} s), column {name}: "
                                     f"{name} = {v:g} is outside its valid range "
                                     f"{spec.range_text()} ({spec.description})") from None

    def indices_in(self, model) -> list[int]:
        """Positions of the scheduled parameters in ``model.param_names`` (InputError if absent)."""
        absent = [n for n in self.names if n not in model.param_names]
        if absent:
            raise InputError(f"input column(s) {absent} are not parameters of {model.name}; "
                             f"it has {list(model.param_names)}")
        return [model.param_names.index(n) for n in self.names]

    def params_at(self, model, p: Sequence[float], t: float | np.ndarray) -> np.ndarray:
        """``p`` [np] with the scheduled parameters at time(s) ``t``: [np] or [np, len(t)]."""
        idx = self.indices_in(model)
        vals = self.at(t)
        p = np.asarray(p, dtype=float)
        if vals.ndim == 1:
            out = p.copy()
            out[idx] = vals
            return out
        out = np.repeat(p[:, None], vals.shape[0], axis=1)
        out[idx, :] = vals.T
        return out


def _specs(family: str | None) -> dict | None:
    if family is None:
        return None
    from ...model.parameters import specs_of

    return specs_of(family)


def _unit(name: str, specs: dict | None) -> str:
    return specs[name].unit if specs and name in specs else ""


def _parse_header(path: Path, header: list[str], specs: dict | None) -> tuple[list[str], list[str]]:
    """(names, column labels as written) of a header line; checks names and units."""
    names, labels = [], []
    for j, cell in enumerate(header):
        m = _HEADER.match(cell)
        if not m:
            raise InputError(f"input file {path}, column {j + 1}: header {cell.strip()!r} is not "
                             f"'name' or 'name [unit]'")
        name, unit = m.group(1), m.group(2)
        expected = "s" if name in TIME_COLUMNS else None
        if expected is None:
            if specs is not None and name not in specs:
                raise InputError(f"input file {path}, column {cell.strip()!r}: {name} is not a "
                                 f"parameter (known: {', '.join(specs)})")
            expected = _unit(name, specs)
        if unit is not None and specs is not None and unit != expected:
            raise InputError(f"input file {path}, column {cell.strip()!r}: unit [{unit}] is not "
                             f"{name}'s SI unit [{expected}] (give SI values)")
        if name in names or (name in TIME_COLUMNS and any(n in TIME_COLUMNS for n in names)):
            raise InputError(f"input file {path}, column {cell.strip()!r}: {name} appears twice")
        names.append(name)
        labels.append(cell.strip())
    return names, labels


# --- exact piecewise-linear integration -------------------------------------------------------
#: cached piece integrators (~6 ms to build each); a file with irregular knots needs one per piece
MAX_CACHED_PIECES = 256


def _piece_integrator(model, rel_grid: np.ndarray, opts):
    """CVODES over (0, rel_grid[-1]] with p(tau) = q[:np] + tau q[np:] (tau from the piece start)."""
    import casadi as ca

    from .simulate import _cache  # per-thread, like the step-input integrators

    cache = _cache("piece_integrators")
    key = (model.hash, str(model.library_path), np.round(rel_grid, 12).tobytes(), opts.method,
           opts.reltol, opts.abstol, opts.max_steps)
    if key not in cache:
        if len(cache) >= MAX_CACHED_PIECES:
            cache.clear()
        n = model.n_params
        tau = ca.MX.sym("tau")
        x = ca.MX.sym("x", model.n_states)
        q = ca.MX.sym("q", 2 * n)
        empty = ca.MX(0, 1)
        ode = model.casadi_function("dae")(tau, x, empty, q[:n] + tau * q[n:], empty)[0]
        cv = {"reltol": opts.reltol, "abstol": opts.abstol, "max_num_steps": opts.max_steps,
              "linear_multistep_method": opts.method}
        cache[key] = ca.integrator("shimmy_ramp", "cvodes", {"t": tau, "x": x, "p": q, "ode": ode},
                                   0.0, list(rel_grid), cv)
    return cache[key]


def fixed_airframe_mass(model, p: np.ndarray, inputs: InputSchedule) -> np.ndarray:
    """``p`` with the airframe mass of an airframe-loaded model frozen for a run whose Fz varies.

    Those models carry m_a = airframe_mass + airframe_mass_ratio * Fz / g (defaults 0 and 1:
    the mass whose weight is a step run's nose load). Under an Fz(t) schedule the Fz part would
    change in time and break the momentum balance, so it is frozen at the schedule's LAST knot,
    taken as the static nose load once lift and braking are gone (the shipped roll-out ends
    taxiing): airframe_mass += ratio * Fz(last) / g, airframe_mass_ratio = 0.
    """
    names = list(model.param_names)
    if "airframe_mass" not in names or "Fz" not in inputs.names:
        return p
    k, r = names.index("airframe_mass"), names.index("airframe_mass_ratio")
    out = p.copy()
    out[k] = p[k] + p[r] * float(inputs.column("Fz")[-1]) / STANDARD_GRAVITY
    out[r] = 0.0
    return out


def schedule_params(model, p: np.ndarray, inputs) -> np.ndarray:
    """``p`` [np] ready for a run under ``inputs``, for either integrator: an
    :class:`InputSchedule` has its names checked against the model and its values against
    their valid ranges, and the airframe mass frozen (:func:`fixed_airframe_mass`). A
    duck-typed schedule (``t``, ``names``, ``values`` only) is taken as it is."""
    if not isinstance(inputs, InputSchedule):
        return p
    inputs.indices_in(model)
    inputs.check_ranges(_specs(model.family))
    return fixed_airframe_mass(model, p, inputs)


class ScheduleStepper:
    """Advances a compiled model over [start, start + duration] under an input schedule.

    ``advance(x, start, duration, rate)`` -> (sample times [k], states [n, k], parameters
    [np, k] at those times), the samples at ``start + (1..N) duration / N`` (N = duration x
    rate, as the step-input runs); raises RuntimeError if CVODES stops. CVODES' statistics
    of every piece are added to ``counters`` (as for the step-input runs).
    """

    def __init__(self, model, p: Sequence[float], inputs: InputSchedule, opts,
                 counters: dict | None = None):
        self.model, self.inputs, self.opts, self.counters = model, inputs, opts, counters
        self.p = schedule_params(model, np.asarray(p, dtype=float), inputs)

    def params(self, t: float | np.ndarray) -> np.ndarray:
        return self.inputs.params_at(self.model, self.p, t)

    def advance(self, x: np.ndarray, start: float, duration: float, rate: float):
        from .simulate import add_cvodes_stats

        n = max(1, int(round(duration * rate)))
        grid = np.linspace(duration / n, duration, n)
        end = start + duration
        eps = 1e-12 * max(1.0, abs(end))
        knots = self.inputs.t[(self.inputs.t > start + eps) & (self.inputs.t < end - eps)]
        edges = [start, *knots.tolist(), end]
        samples = start + grid
        ts, xs, ps = [], [], []
        x = np.asarray(x, dtype=float)
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            mine = samples[(samples > a + eps) & (samples <= b + eps)]
            rel = mine - a
            extra = rel.size == 0 or abs(rel[-1] - (b - a)) > eps
            rel_grid = np.append(rel, b - a) if extra else rel
            pa, pb = self.params(a), self.params(b)
            slope = (pb - pa) / (b - a)
            integ = _piece_integrator(self.model, rel_grid, self.opts)
            seg = np.asarray(integ(x0=x, p=np.concatenate([pa, slope]))["xf"]).reshape(
                self.model.n_states, -1)
            add_cvodes_stats(self.counters, integ)
            x = seg[:, -1].copy()
            keep = seg[:, :rel.size]
            ts.append(mine)
            xs.append(keep)
            ps.append(pa[:, None] + slope[:, None] * rel[None, :])
        return np.concatenate(ts), np.concatenate(xs, axis=1), np.concatenate(ps, axis=1)


# --- the shipped synthetic landing roll-out ---------------------------------------------------
@dataclass(frozen=True)
class RolloutSpec:
    """A synthetic landing roll-out of a mid-size transport (SI units).

    The nose gear touches down at ``v_touchdown`` after derotation. The wing still carries
    ``lift_ratio`` of the weight at touchdown; spoilers cut the lift coefficient to
    ``spoiler_factor`` of its value over ``spoiler_time``, and lift scales with V^2. Braking
    starts at ``brake_start`` and ramps over ``brake_ramp`` to ``decel_brake``; before it the
    aircraft decelerates at ``decel_roll`` (drag, idle reverse). Braking fades linearly over
    the last ``fade_dv`` above ``v_taxi``, which is then held. The nose-gear load is its
    static share of the weight not carried by the wing plus the braking load transfer:
    Fz = nose_share (m g - L) + m a h_cg / wheelbase.
    """

    mass: float = 60000.0
    nose_share: float = 0.10
    h_cg: float = 2.5
    wheelbase: float = 12.6
    v_touchdown: float = 70.0
    v_taxi: float = 10.0
    lift_ratio: float = 0.9
    spoiler_factor: float = 0.3
    spoiler_time: float = 2.0
    decel_roll: float = 1.0
    brake_start: float = 2.0
    brake_ramp: float = 1.0
    decel_brake: float = 3.0
    fade_dv: float = 5.0
    t_end: float = 30.0
    knot_step: float = 0.5
    g: float = 9.81


def landing_rollout(spec: RolloutSpec | None = None) -> InputSchedule:
    """The synthetic landing roll-out schedule (V [m/s], Fz [N]) at knots every
    ``spec.knot_step`` s; V and the deceleration are integrated on a 1 ms grid."""
    s = spec or RolloutSpec()
    dt = 1e-3
    tf = np.arange(0.0, s.t_end + dt / 2, dt)
    V = np.empty_like(tf)
    a = np.empty_like(tf)
    v = s.v_touchdown
    for i, t in enumerate(tf):
        brake = s.decel_brake * min(1.0, max(0.0, (t - s.brake_start) / s.brake_ramp))
        decel = max(s.decel_roll, brake)
        fade = min(1.0, max(0.0, (v - s.v_taxi) / s.fade_dv))
        a[i] = decel * fade
        V[i] = v
        v = max(s.v_taxi, v - a[i] * dt)
    cl = 1.0 - (1.0 - s.spoiler_factor) * np.clip(tf / s.spoiler_time, 0.0, 1.0)
    lift = s.lift_ratio * s.mass * s.g * (V / s.v_touchdown) ** 2 * cl
    Fz = s.nose_share * (s.mass * s.g - lift) + s.mass * a * s.h_cg / s.wheelbase
    knots = np.arange(0.0, s.t_end + s.knot_step / 2, s.knot_step)
    idx = np.rint(knots / dt).astype(int)
    return InputSchedule(knots, ("V", "Fz"), np.column_stack([np.round(V[idx], 4),
                                                              np.round(Fz[idx], 1)]))


ROLLOUT_COMMENT = ("Synthetic landing roll-out made by\n"
                   "nlgshimmy.analysis.nonlinear.inputs.landing_rollout()\n"
                   "(RolloutSpec defaults; see docs/simulation.md, 'Time-varying inputs'): touchdown at\n"
                   "70 m/s, spoilers cut the lift, braking at 3 m/s^2 to taxi speed 10 m/s; Fz is the nose\n"
                   "gear's share of the weight not carried by the wing plus the braking load transfer.")


def write_rollout_example(path: str | Path = ROLLOUT_EXAMPLE) -> Path:
    """Regenerate the shipped example file (``python -m nlgshimmy.analysis.nonlinear.inputs``)."""
    return landing_rollout().to_csv(path, ROLLOUT_COMMENT)


if __name__ == "__main__":  # pragma: no cover
    print(write_rollout_example())
