"""CLI commands of the nonlinear analysis: ``simulate``, ``map``, ``reproduce``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

from ..cli import (
    MODEL_HELP,
    UsageError,
    add_memory_arg,
    add_param_args,
    add_parser,
    add_progress_arg,
    check_workers,
    interrupt_exit_code,
    output_folder,
    params_from_args,
    parse_range,
)

#: metrics window [s] when --window is not given and --t-end is longer than it
DEFAULT_WINDOW = 5.0
#: --max-memory default [MB]: analysis.nonlinear.simulate.DEFAULT_MAX_MEMORY (not imported here: the
#: parser is built without loading CasADi; a test keeps the two equal)
DEFAULT_MAX_MEMORY_MB = 2000.0
#: exit status of ``map`` when some points failed (map.nc written; a rerun retries them)
MAP_POINTS_FAILED = 1

MAP_EPILOG = """exit status:
  0    every point has a result (ok, diverged or state-limit points are results)
  1    some points failed (no static equilibrium, the integrator stopped inside the limits, or a
       worker raised or died): map.nc is written with status 'failed' there, a summary goes
       to stderr, and running the same command again retries only those points
  2    bad input, or --out holds another map or is in use by another run (lock)
  130  interrupted by Ctrl-C (SIGINT), 143 by SIGTERM: finished chunks are kept in
       OUT/partial, run the same command again to resume"""


#: simulated time [s] when --t-end is not given (the paper's 30 s)
DEFAULT_T_END = 30.0
#: --rtol above this is refused: nonlinear5 at V = 60 m/s, Fz = 100 kN gives delta_amp 0.0269 rad
#: at rtol <= 1e-3, 0.0288 at 3e-3, 0.0376 at 1e-2 (+40 %); at 0.5 a stable point "diverges"
RTOL_MAX = 1e-2
#: --rtol above this gets a note (amplitudes off by several percent)
RTOL_NOTE = 1e-3
#: --rtol below this is refused: tighter than double precision can hold over a run's steps
RTOL_MIN = 1e-12


def _add_sim_args(p: argparse.ArgumentParser, t_end_help: str = "") -> None:
    p.add_argument("--t-end", type=float, default=None,
                   help=f"simulated time [s] (default: {DEFAULT_T_END!r}{t_end_help})")
    p.add_argument("--psi0", type=float, default=0.02, help="initial torsion psi(0) [rad]")
    p.add_argument("--delta0", type=float, default=0.0,
                   help="initial lateral angle added to delta(0) [rad] (default 0)")
    _add_start_arg(p)
    p.add_argument("--window", type=float, default=None,
                   help=f"final window for the metrics [s], 0 < window < t_end (default {DEFAULT_WINDOW:g}, "
                        f"or t_end/3 if --t-end <= {DEFAULT_WINDOW:g})")
    p.add_argument("--integrator", choices=("generated", "cvodes"), default="generated",
                   help="generated: the model library's run routine; cvodes: the reference")
    p.add_argument("--method", choices=("adams", "bdf"), default=None,
                   help="--integrator cvodes only: its method (default adams)")
    p.add_argument("--rtol", type=float, default=1e-6,
                   help=f"relative tolerance (both integrators), at most {RTOL_MAX:g}; a note above "
                        f"{RTOL_NOTE:g}")
    p.add_argument("--atol", type=float, default=1e-8,
                   help="absolute tolerance (both integrators), below --stable-amplitude")
    p.add_argument("--stroke-atol", type=float, default=None,
                   help="generated integrator only: absolute tolerance of eta [m] and eta_dot [m/s] "
                        "(default 1e-06)")
    p.add_argument("--stiffness", choices=("auto", "explicit", "implicit"), default=None,
                   help="generated integrator only: auto (default: Dormand-Prince, switched to the "
                        "implicit Rosenbrock pair while the explicit step is stability-limited), "
                        "explicit (Dormand-Prince only) or implicit (Rosenbrock only)")
    p.add_argument("--stable-amplitude", type=float, default=1e-3,
                   help="psi and delta amplitudes below this are 'stable' [rad]")
    p.add_argument("--dominance-ratio", type=float, default=1.0,
                   help="psi_amp >= ratio * delta_amp is 'rotational-dominant'")
    p.add_argument("--growth-tol", type=float, default=0.01,
                   help="a response growing faster than this at t_end is 'growing' (not settled: "
                        "neither stable nor shimmy) [1/s]")
    p.add_argument("--shimmy-amplitude", type=float, default=5e-3,
                   help="a response below this (larger of psi and delta amplitudes) that neither "
                        "grows nor decays is 'onset', not shimmy [rad]")


def _add_starts_arg(p: argparse.ArgumentParser, what: str, besides: str = "--psi0 (and --delta0)") -> None:
    p.add_argument("--starts", nargs="+", default=None, metavar="NAME=V1,V2",
                   help=f"extra initial conditions {what}, besides {besides}: items "
                        f"psi0=V1,V2,... and delta0=V1,... [rad], each value one start with the other angle "
                        f"0 (e.g. --starts psi0=0.01,0.05,0.2 delta0=0.01); every distinct attractor reached "
                        f"is kept "
                        f"(docs/simulation.md, 'Coexisting attractors')")


def parse_starts_arg(args: argparse.Namespace) -> tuple:
    """The extra Starts of ``--starts`` (() without it); UsageError on bad text."""
    from ..analysis.nonlinear.attractors import StartsError, parse_starts

    if not getattr(args, "starts", None):
        return ()
    try:
        return parse_starts(args.starts)
    except StartsError as exc:
        raise UsageError(str(exc)) from None


def _add_start_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--start", choices=("paper", "static"), default="paper",
                   help="initial state of the models with a stroke: 'paper' (default: strut extended, "
                        "tyre unloaded, V and Fz as steps at t = 0) or 'static' (static equilibrium); "
                        "5th-order models always start at the static equilibrium")


def metrics_window(t_end: float, window: float | None) -> float:
    """The metrics window [s] for --t-end / --window: 0 < window < t_end, so the window never
    holds the initial condition t = 0; without --window: DEFAULT_WINDOW, or t_end/3 (with a note
    on stderr) when t_end <= DEFAULT_WINDOW."""
    if not (t_end > 0 and math.isfinite(t_end)):
        raise UsageError(f"--t-end {t_end:g} s is outside its valid range (0, inf) s")
    if window is None:
        if t_end > DEFAULT_WINDOW:
            return DEFAULT_WINDOW
        print(f"note: --t-end {t_end:g} s is not longer than the default --window {DEFAULT_WINDOW:g} s; "
              f"using --window {t_end / 3:.4g} s (t_end/3)", file=sys.stderr)
        return t_end / 3
    if not (0 < window < t_end):
        raise UsageError(f"--window {window:g} s is outside its valid range (0, t_end={t_end:g}) s: the "
                         f"metrics window must end at t_end and start after the initial condition at t = 0")
    return window


def sim_options_from_args(args: argparse.Namespace, record: str = "window"):
    """(SimulationOptions, MetricOptions) from the simulation options of ``simulate`` / ``map``."""
    from ..analysis.nonlinear.metrics import MetricOptions
    from ..analysis.nonlinear.simulate import SimulationOptions

    if args.t_end is None:
        args.t_end = DEFAULT_T_END
    window = metrics_window(args.t_end, args.window)
    check_integrator_options(args)
    try:
        sim = SimulationOptions(t_end=args.t_end, psi0=args.psi0, delta0=args.delta0, start=args.start,
                                window=window,
                                method=args.method or "adams", reltol=args.rtol, abstol=args.atol,
                                record=record, integrator=args.integrator,
                                stroke_abstol=1e-6 if args.stroke_atol is None else args.stroke_atol,
                                stiffness=args.stiffness or "auto")
        met = MetricOptions(stable_amplitude=args.stable_amplitude, dominance_ratio=args.dominance_ratio,
                            growth_tol=args.growth_tol, shimmy_amplitude=args.shimmy_amplitude)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return sim, met


def check_integrator_options(args: argparse.Namespace) -> None:
    """UsageError for an option the chosen integrator would ignore or a tolerance that cannot
    give a result; a note on stderr for a loose one (the reason in both)."""
    own = {"generated": ("--stiffness", "--stroke-atol"), "cvodes": ("--method",)}
    given = {"--method": args.method, "--stiffness": args.stiffness, "--stroke-atol": args.stroke_atol}
    for integrator, options in own.items():
        for option in options:
            if integrator != args.integrator and given[option] is not None:
                raise UsageError(f"{option} is an option of --integrator {integrator}; the "
                                 f"{args.integrator} integrator would ignore it")
    rtol, atol = args.rtol, args.atol
    if not RTOL_MIN <= rtol <= RTOL_MAX:
        raise UsageError(
            f"--rtol {rtol:g} is outside its valid range [{RTOL_MIN:g}, {RTOL_MAX:g}]: "
            + ("tighter than double precision can hold over the steps of a run" if rtol < RTOL_MIN else
               "the integrator's error would be of the size of the shimmy amplitudes (nonlinear5 at "
               "60 m/s, 100 kN: delta_amp +40 % at rtol 1e-2; at 0.5 a stable point 'diverges')"))
    if rtol > RTOL_NOTE:
        print(f"note: --rtol {rtol:g} is loose: limit-cycle amplitudes can be off by several percent "
              f"(nonlinear5 at 60 m/s, 100 kN: delta_amp 0.0288 rad at 3e-3 against 0.0269 at <= "
              f"{RTOL_NOTE:g}); use <= {RTOL_NOTE:g} for results", file=sys.stderr)
    if not 0 < atol < args.stable_amplitude:
        raise UsageError(f"--atol {atol:g} is outside its valid range (0, --stable-amplitude = "
                         f"{args.stable_amplitude:g}): amplitudes below the integrator's absolute "
                         f"error cannot be told from 'stable'")
    if atol > 1e-2 * args.stable_amplitude:
        print(f"note: --atol {atol:g} is more than 1 % of --stable-amplitude {args.stable_amplitude:g}: "
              f"amplitudes near the stability threshold are within the integrator's error",
              file=sys.stderr)


def note_undisturbed_start(model, p, sim) -> None:
    """A note on stderr when a run starts undisturbed (psi0 = delta0 = 0) at a static equilibrium
    that is linearly unstable: nothing then moves it, and the run reads 'stable'."""
    if sim.psi0 != 0 or sim.delta0 != 0:
        return
    import numpy as np

    from ..analysis.linear.equilibrium import EquilibriumError, solve_equilibrium

    try:
        x = solve_equilibrium(model, p)
    except EquilibriumError:
        return  # the run itself reports that
    re = float(np.max(np.linalg.eigvals(model.jac_x(x, p)).real))
    if re > 0:
        print(f"note: --psi0 0 and --delta0 0 leave the straight-rolling equilibrium undisturbed, but it "
              f"is linearly unstable here (max Re(lambda) = {re:.3g} 1/s): nothing moves the gear off "
              f"it, so the run stays there and reads 'stable'; give a disturbance, e.g. --psi0 0.02",
              file=sys.stderr)


def json_safe(value: object) -> object:
    """``value`` with numpy scalars as Python numbers and NaN / inf as None (valid JSON: null)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str):  # numpy scalar
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def check_no_set_of(assignments: list[str], options: dict[str, str]) -> None:
    """UsageError if ``--set`` gives a parameter that an option sets (``options``: name -> option)."""
    from ..model.parameters import parse_assignments

    given = parse_assignments(assignments)
    for name, option in options.items():
        if name in given:
            raise UsageError(f"--set {name}={given[name]:g} conflicts with {option}, which sets {name}; "
                             f"give {name} with {option} only")


def _cmd_simulate(args: argparse.Namespace) -> int:
    import nlgshimmy

    from ..analysis.nonlinear.metrics import STROKE_RATE_TOL, stroke_settled
    from ..analysis.nonlinear.simulate import MemoryLimitError, check_memory, simulate

    if not (args.max_memory > 0 and math.isfinite(args.max_memory)):
        raise UsageError(f"--max-memory {args.max_memory:g} MB is outside its valid range (0, inf) MB")
    inputs = _inputs_from_args(args)
    starts = parse_starts_arg(args)
    if starts and inputs is not None:
        raise UsageError("--starts conflicts with --inputs: several starts are for step inputs "
                         "(--velocity, --fz)")
    set_by = ({n: "--inputs" for n in inputs.names} if inputs is not None
              else {"V": "--velocity", "Fz": "--fz"})
    check_no_set_of(args.assignments, set_by)
    model = nlgshimmy.load(args.model)
    if inputs is None:
        args.assignments = [*args.assignments, f"V={args.velocity}", f"Fz={args.fz}"]
    pset, p = params_from_args(args, model)
    sim, met = sim_options_from_args(args, record="full")
    if inputs is None:
        note_undisturbed_start(model, p, sim)
    try:
        check_memory(model, sim, args.max_memory * 1e6)
    except MemoryLimitError as exc:
        raise UsageError(str(exc).replace("max_memory", "--max-memory").replace("t_end", "--t-end")) from None
    out = output_folder(args.out)
    try:
        result = simulate(model, p, sim, inputs=inputs, max_memory=args.max_memory * 1e6,
                          progress=not args.no_progress)
    except ValueError as exc:  # inputs that do not fit the model (names, ranges)
        raise UsageError(str(exc)) from None
    written = [result.save(out / f"history.{args.format}")]
    plot = out / "history.png"
    m = result.metrics(met)
    multi = _other_starts(model, p, sim, met, m, starts) if starts else None
    if result.t.size > 1:  # a run that did not start (no equilibrium) has nothing to draw
        if multi is not None:
            _plot_starts(result, multi, plot)
        elif inputs is None:
            result.plot(plot)
        else:
            written.append(_plot_input_run(model, p, inputs, result, out, sim.t_end))
        written.append(plot)
    else:
        plot.unlink(missing_ok=True)  # never leave an older run's plot next to this result
    pv = dict(zip(model.param_names, result.p, strict=True))
    where = (f"inputs {args.inputs} (t = 0: V={pv['V']:g} m/s, Fz={pv['Fz']:g} N)" if inputs is not None
             else f"V={args.velocity:g} m/s Fz={args.fz:g} N")
    summary = {"model": model.name, "model_hash": model.hash, "V": pv["V"], "Fz": pv["Fz"],
               **({"inputs": str(args.inputs)} if inputs is not None else {}),
               "status": result.status, "message": result.message, "t_stop": result.t_stop,
               **asdict(m), "integrator": result.integrator, "counters": result.counters,
               **(_starts_summary(multi) if multi is not None else {})}
    (out / "metrics.json").write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n")
    written.append(out / "metrics.json")
    amplitudes = [f"psi_amp={m.psi_amp:.4g} rad"]
    if "delta" in model.state_names:  # a model without the lateral DoF has no delta amplitudes
        amplitudes += [f"delta_amp={m.delta_amp:.4g} rad", f"delta*={m.delta_star_amp:.4g} m"]
    print(f"{model.name} {where}: {result.status}"
          f"{' (' + result.message + ')' if result.message else ''}; {m.classification}, "
          f"{', '.join(amplitudes)}, f={m.frequency:.4g} Hz")
    if multi is not None:
        lines = multi.describe().replace("\n", "\n  ")
        print(f"{multi.n_attractors} distinct attractor(s) from {len(multi.starts)} starts"
              f"{' (multistable)' if multi.multistable else ''}:\n  {lines}")
    if not stroke_settled(m):
        print(f"note: the stroke is still moving in the metrics window (mean stroke rate "
              f"{m.eta_rate:.3g} m/s, more than {STROKE_RATE_TOL:g} m/s): lengthen --t-end", file=sys.stderr)
    print(f"wrote {', '.join(str(f) for f in written)}")
    if result.status == "failed":
        print(f"nlgshimmy simulate: run failed at t = {result.t_stop:g} s: {result.message}", file=sys.stderr)
        return 1
    return 0


def _other_starts(model, p, sim, met, first, starts):
    """PointAttractors of the run's own start (metrics ``first``, already run) and the extra
    ``starts`` (run here, full records)."""
    from ..analysis.nonlinear.attractors import PointAttractors, Start, group_attractors, run_starts

    own = Start.of(sim)
    extra = tuple(s for s in starts if s != own)
    rest = run_starts(model, p, extra, sim, met, keep_results=True) if extra else None
    metrics = (first, *(rest.metrics if rest else ()))
    of, att = group_attractors([x.classification for x in metrics], [x.psi_amp for x in metrics],
                               [x.delta_amp for x in metrics], [x.frequency for x in metrics],
                               stable_amplitude=met.stable_amplitude,
                               growth=[x.growth_rate for x in metrics])
    return PointAttractors((own, *extra), metrics, tuple(att), tuple(of),
                           (None, *(rest.results if rest else ())))


def _plot_starts(result, multi, path: Path) -> None:
    """history.png with the run of every start overlaid (labels: start and class)."""
    from ..analysis.figures.nonlinear_figures import plot_time_history

    fig = plot_time_history(result, None, label=f"{multi.starts[0].label}: {multi.metrics[0].classification}")
    panels = [ax for ax in fig.axes if ax.lines]
    for start, met, r in zip(multi.starts[1:], multi.metrics[1:], multi.results[1:], strict=True):
        if r.t.size > 1:
            plot_time_history(r, None, axes=panels, label=f"{start.label}: {met.classification}")
    panels[0].legend(fontsize=7, loc="upper right")
    panels[0].set_title(panels[0].get_title() + f"; {multi.n_attractors} attractor(s) from "
                        f"{len(multi.starts)} starts", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    import matplotlib.pyplot as plt

    plt.close(fig)


def _starts_summary(multi) -> dict:
    """metrics.json entries of a run from several starts."""
    return {"starts": [{"start": s.label, "psi0": s.psi0, "delta0": s.delta0, **asdict(m), "attractor": k}
                       for s, m, k in zip(multi.starts, multi.metrics, multi.attractor_of, strict=True)],
            "attractors": [asdict(a) for a in multi.attractors], "multistable": multi.multistable}


def _inputs_from_args(args: argparse.Namespace):
    """The InputSchedule of ``--inputs`` (None without it); checks --velocity/--fz and sets the
    default --t-end to the file's last time."""
    from ..analysis.nonlinear.inputs import InputError, InputSchedule

    if args.inputs is None:
        missing = [o for o, v in (("--velocity", args.velocity), ("--fz", args.fz)) if v is None]
        if missing:
            raise UsageError(f"give {' and '.join(missing)} (step inputs) or --inputs FILE.csv "
                             f"(time-varying inputs)")
        return None
    given = [o for o, v in (("--velocity", args.velocity), ("--fz", args.fz)) if v is not None]
    if given:
        raise UsageError(f"{' and '.join(given)} {'conflict' if len(given) > 1 else 'conflicts'} with "
                         f"--inputs, which gives V and Fz over time")
    try:
        inputs = InputSchedule.from_csv(args.inputs)
    except InputError as exc:
        raise UsageError(str(exc)) from None
    if args.t_end is None:
        if not inputs.t_end > 0:
            raise UsageError(f"--inputs {args.inputs}: the last time t = {inputs.t_end:g} s must be > 0 "
                             f"(runs start at t = 0)")
        args.t_end = inputs.t_end
    if inputs.t[0] > 0:
        first = ", ".join(f"{n}={v:g}" for n, v in zip(inputs.names, inputs.values[0], strict=True))
        print(f"note: --inputs {args.inputs} starts at t = {inputs.t[0]:g} s; runs start at t = 0, so its "
              f"first row ({first}) is held from t = 0 to {inputs.t[0]:g} s", file=sys.stderr)
    return inputs


def _plot_input_run(model, p, inputs, result, out: Path, t_end: float) -> Path:
    """history.png (response, inputs, margin) and margin.csv of a run under time-varying inputs."""
    from ..analysis.figures.input_run_figure import plot_input_run
    from ..analysis.linear.margin import margin_along

    margin = margin_along(model, p, inputs, t_end=t_end)
    plot_input_run(result, margin, out / "history.png")
    print(margin.describe())
    return margin.save(out / "margin.csv")


def _cmd_map(args: argparse.Namespace) -> int:
    import time

    import nlgshimmy

    from ..analysis.nonlinear.folder_lock import FolderBusy
    from ..analysis.nonlinear.maps import PARTIAL, MapError, plan_map, run_map
    from ..analysis.nonlinear.sweep_backends import SchedulerError
    from ..analysis.sizes import check_size, map_bytes
    from ..model.parameters import parse_assignments

    check_no_set_of(args.assignments, {"V": "--v-range", "Fz": "--fz-range"})
    velocities = parse_range(args.v_range, "--v-range")
    forces = parse_range(args.fz_range, "--fz-range")
    n_points = len(velocities) * len(forces)
    check_size(f"a map of {len(velocities)} x {len(forces)} = {n_points:.4g} points", map_bytes(n_points),
               args.max_memory, "give fewer points (--v-range / --fz-range a:b:n)")
    if args.dask and args.scheduler:
        raise UsageError("--dask starts a local dask cluster and --scheduler connects to a running one: "
                         "give one of them")
    check_workers(args.workers)
    if args.chunk_size is not None and args.chunk_size < 1:
        raise UsageError(f"--chunk-size must be an integer >= 1 (points per task; omit it for automatic), "
                         f"got {args.chunk_size}")
    starts = parse_starts_arg(args)
    model = nlgshimmy.load(args.model)
    pset = model.parameters(args.params)
    sim, met = sim_options_from_args(args)
    if sim.psi0 == 0 and sim.delta0 == 0:
        print("note: --psi0 0 and --delta0 0 leave every point's straight rolling undisturbed: points "
              "whose equilibrium is linearly unstable stay on it and read 'stable'; give a "
              "disturbance, e.g. --psi0 0.02", file=sys.stderr)
    output_folder(args.out)
    t0 = time.perf_counter()
    try:
        plan = plan_map(model, velocities, forces, pset, parse_assignments(args.assignments), sim, met,
                        starts=starts)
        result = run_map(plan, args.out, workers=args.workers, scheduler=args.scheduler,
                         dask_local=args.dask, chunk_size=args.chunk_size,
                         progress=not args.no_progress, timeout=args.timeout)
    except (MapError, SchedulerError, FolderBusy) as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt as exc:
        print(f"interrupted: finished points are kept in {Path(args.out) / PARTIAL}; run the same "
              f"command again to resume", file=sys.stderr)
        return interrupt_exit_code(exc)
    dt = time.perf_counter() - t0
    out = Path(args.out)
    if not args.no_plot and result.plot_amplitudes(out / "amplitudes.png") is None:
        print("amplitudes.png skipped: a single-point map has no amplitude plot")
    counts = ", ".join(f"{k} {v}" for k, v in result.counts().items())
    resumed = plan.n_points - (result.n_computed or 0)
    print(f"{model.name}: {plan.n_points} points ({counts}), {result.n_computed} computed"
          f"{f' and {resumed} resumed from {out / PARTIAL}' if resumed else ''} in {dt:.1f} s; "
          f"wrote {out / 'map.nc'}")
    if plan.starts:
        multi = int(result.multistable().sum())
        print(f"starts {', '.join(s.label for s in plan.all_starts)} ({plan.runs_per_point} runs per point): "
              f"{multi} of {plan.n_points} points multistable (more than one distinct attractor)")
    if result.n_failed:
        shown = "".join(f"\n  {f}" for f in result.failures[:5])
        more = f"\n  ... ({len(result.failures) - 5} more)" if len(result.failures) > 5 else ""
        print(f"nlgshimmy map: {result.n_failed} of {plan.n_points} points failed (status 'failed' in "
              f"map.nc){': chunk errors:' if result.failures else ''}{shown}{more}"
              f"{failure_reasons(result, model, sim.t_end)}\nrun the same command "
              f"again to retry the failed points (finished points are kept)", file=sys.stderr)
        return MAP_POINTS_FAILED
    return 0


def failure_reasons(result, model, t_end: float, shown: int = 3) -> str:
    """Why a map's points failed, from what map.nc keeps (t_stop) and, for runs that never
    started, the equilibrium solve at the first of them: lines for the stderr summary."""
    import numpy as np

    from ..analysis.linear.equilibrium import EquilibriumError, solve_equilibrium
    from ..analysis.nonlinear.maps import FAILED

    ds = result.dataset
    failed = ds["status"].values == FAILED
    if not failed.any():
        return ""
    iv, jf = np.nonzero(failed)
    V, F, t_stop = ds["V"].values[iv], ds["Fz"].values[jf], ds["t_stop"].values[iv, jf]
    lines = []
    never = t_stop <= 0
    if never.any():
        k = int(np.flatnonzero(never)[0])
        reason = "no initial state"
        try:
            p = result_params(ds, model, V[k], F[k])
            solve_equilibrium(model, p)
        except EquilibriumError as exc:
            reason = f"no static equilibrium ({str(exc)[:160]})"
        except Exception as exc:  # noqa: BLE001 - a summary line, never a second failure
            reason = f"{type(exc).__name__}: {exc}"
        lines.append(f"{int(never.sum())} never started (t_stop = 0), e.g. V = {V[k]:g} m/s, "
                     f"Fz = {F[k]:g} N: {reason}")
    stopped = ~never
    if stopped.any():
        pts = ", ".join(f"({V[k]:g} m/s, {F[k]:g} N) at t = {t_stop[k]:.4g} s"
                        for k in np.flatnonzero(stopped)[:shown])
        lines.append(f"{int(stopped.sum())} stopped before t_end = {t_end:g} s inside the state limits "
                     f"(the integrator gave up: step size or step count): {pts}"
                     f"{' ...' if stopped.sum() > shown else ''}")
    return "".join(f"\n  {line}" for line in lines)


def result_params(ds, model, v: float, fz: float):
    """The parameter vector of a map point from map.nc's ``p_<name>`` attributes."""
    import numpy as np

    values = {n: float(ds.attrs[f"p_{n}"]) for n in model.param_names if f"p_{n}" in ds.attrs}
    values.update(V=float(v), Fz=float(fz))
    return np.array([values[n] for n in model.param_names])


def parse_points(text: str | None) -> dict | None:
    """``A=V:FZ,B=V:FZ,...`` -> {"A": (V, FZ), ...} (m/s, N)."""
    from ..model.parameters import NLG_SPECS, ParameterError

    if not text:
        return None
    specs = {s.name: s for s in NLG_SPECS}
    points = {}
    for item in text.split(","):
        try:
            name, value = item.split("=")
            v, f = (float(t) for t in value.split(":"))
        except ValueError:
            raise UsageError(f"--points expects NAME=V:FZ[,NAME=V:FZ...], got {item!r}") from None
        for value, spec in ((v, specs["V"]), (f, specs["Fz"])):
            try:
                spec.check(value)
            except ParameterError as exc:
                raise UsageError(f"--points {item!r}: {exc}") from None
        points[name.strip()] = (v, f)
    return points


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from ..analysis.nonlinear.folder_lock import FolderBusy
    from ..analysis.nonlinear.maps import MapError
    from ..analysis.nonlinear.sweep_backends import SchedulerError
    from ..analysis.reproduce import reproduce
    from ..model.parameters import load_parameter_set, parse_assignments

    check_workers(args.workers)
    swept = sorted({"V", "Fz"} & set(parse_assignments(args.assignments)))
    if swept:  # every figure sweeps V and Fz: the value would be ignored (and break index.md)
        raise UsageError(f"--set {', '.join(swept)}: reproduce sweeps V and Fz in every map and "
                         f"boundary, so a fixed value would be ignored; give the other parameters "
                         f"only (time-history points: --points NAME=V:FZ)")
    points = parse_points(args.points)
    base, ref = None, "seed-table1"
    if args.params or args.assignments:
        ref = args.params or "seed-table1"
        base = load_parameter_set(ref)
        overrides = parse_assignments(args.assignments)
        if overrides:
            base = base.with_values(**overrides)
            ref += "".join(f" --set {a}" for a in args.assignments)
    starts = parse_starts_arg(args)
    output_folder(args.out)
    try:
        index = reproduce(args.out, quick=args.quick, workers=args.workers, scheduler=args.scheduler,
                          progress=not args.no_progress, points=points,
                          base=base, base_ref=ref, start=args.start, starts=starts)
    except (MapError, SchedulerError, FolderBusy) as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt as exc:
        print(f"interrupted: the finished map points are kept in {Path(args.out) / 'maps'} (each "
              f"map's partial/); run the same command again to resume", file=sys.stderr)
        return interrupt_exit_code(exc)
    print(f"wrote {index}")
    return 0


def register(sub) -> None:
    p = add_parser(sub, "simulate", help="one nonlinear time simulation (paper protocol) with metrics",
                       description="One nonlinear time simulation with metrics (time history, "
                       "metrics.json, history.png; with --inputs also margin.csv).")
    p.add_argument("--model", required=True, help=MODEL_HELP)
    p.add_argument("--velocity", type=float, default=None, help="forward velocity V [m/s] (a step)")
    p.add_argument("--fz", type=float, default=None, help="vertical force Fz [N] (a step)")
    p.add_argument("--inputs", metavar="FILE.csv", default=None,
                   help="time-varying inputs instead of --velocity/--fz: columns t [s], V [m/s], Fz [N] "
                        "(piecewise-linear; see docs/simulation.md)")
    p.add_argument("--format", choices=("csv", "nc"), default="csv", help="time-history file format")
    p.add_argument("--max-memory", type=float, default=DEFAULT_MAX_MEMORY_MB, metavar="MB",
                   help=f"refuse a run whose history (1 kHz samples x (time, states, outputs) x 8 B) "
                        f"would exceed this [MB] (default {DEFAULT_MAX_MEMORY_MB:g})")
    add_progress_arg(p, "no progress bar on long runs")
    p.add_argument("--out", required=True, help="output folder")
    _add_starts_arg(p, "run as well (history.png overlays every run; metrics.json lists each start's "
                       "outcome and the distinct attractors; the history file is the --psi0 run's)")
    add_param_args(p)
    _add_sim_args(p, ", or the last time of --inputs")
    p.set_defaults(func=_cmd_simulate)

    p = add_parser(sub, "map", help="nonlinear shimmy map over (V, Fz), resumable, parallel",
                   description="Nonlinear shimmy map over (V, Fz): resumable, parallel.", epilog=MAP_EPILOG)
    p.add_argument("--model", required=True, help=MODEL_HELP)
    p.add_argument("--v-range", required=True, metavar="A:B:N", help="forward velocities [m/s]")
    p.add_argument("--fz-range", required=True, metavar="A:B:N", help="vertical forces [N]")
    p.add_argument("--workers", type=int, default=2, help="local worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on a dask.distributed scheduler, e.g. tcp://host:8786")
    p.add_argument("--dask", action="store_true", help="run on a local dask cluster of --workers")
    p.add_argument("--timeout", type=float, default=10.0, help="scheduler connect timeout [s]")
    p.add_argument("--chunk-size", type=int, default=None, help="points per task (default: auto)")
    add_progress_arg(p, "no progress bar")
    p.add_argument("--no-plot", action="store_true", help="skip amplitudes.png")
    add_memory_arg(p, "a map")
    p.add_argument("--out", required=True, help="output folder (map.nc; rerun to resume)")
    _add_starts_arg(p, "run at every point")
    add_param_args(p)
    _add_sim_args(p)
    p.set_defaults(func=_cmd_map)

    p = add_parser(sub, "reproduce", help="every figure of the paper this project can make, with index.md")
    p.add_argument("--quick", action="store_true", help="coarse grids (a few minutes on 2 cores)")
    p.add_argument("--out", required=True, help="output folder (maps are resumable)")
    p.add_argument("--workers", type=int, default=2, help="local worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None, help="dask.distributed scheduler")
    p.add_argument("--points", default=None, metavar="A=V:FZ,...",
                   help="points for the time histories instead of the automatic A, B, C")
    _add_start_arg(p)
    _add_starts_arg(p, "run at every point of the case maps (the recommended set "
                       "psi0=0.01,0.05,0.2 delta0=0.01 makes 5 runs per point)", "the paper's psi0 = 0.02")
    add_progress_arg(p, "no progress bars")
    add_param_args(p)
    p.set_defaults(func=_cmd_reproduce)
