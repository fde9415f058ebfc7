"""CLI of the bifurcation analysis: ``hopf``, ``cycles``, ``atlas``.

::

    nlgshimmy hopf --model NAME [--along P1] [--locate P2] (--values LIST | --range a:b:n)
                   [--locate-range lo:hi] [--points-only] [--max-steps N] [--h-max H]
                   [--set name=value ...] [--params FILE] --out DIR

Hopf points (with the first Lyapunov coefficient l1: supercritical = soft onset,
subcritical = hard onset, and the critical mode) at every value of P1, refined from the
crossings ``boundary`` finds; with more than one value, the Hopf curves through them are
continued across [min, max] of P1 x the locate range, with their generalized-Hopf,
double-Hopf and zero-Hopf points. Writes hopf_points.csv, hopf_curves.csv,
hopf_special.csv, hopf.json and hopf.png.

::

    nlgshimmy cycles --model NAME [--free V] [--start hopf|simulation] --at VALUE
                     [--range lo:hi] [--direction up|down] [--ntst N] [--ncol N]
                     [--max-steps N] [--h-max H] [--check N] [--set ...] --out DIR

A branch of limit cycles in the free parameter, from the Hopf point next to --at or from
the settled time-integration cycle at --at; Floquet stability, LPC/PD/NS points; writes
cycles.nc and cycles.png (amplitude diagram, with --check N time integrations overlaid).

::

    nlgshimmy atlas --model NAME [--v-range a:b] [--fz-range a:b] [--slices N] [--workers N]
                    [--hopf-scan N] [--probes N] [--verify N] [--map MAP.nc] [--linear]
                    [--set ...] --out DIR

The stability atlas of a (V, Fz) window: every piece of the Hopf curves (boundary scan at
--hopf-scan velocities and along both Fz edges) with its GH, double-Hopf and zero-Hopf
points, cycle slices (from Hopf points and from --probes settled runs per slice),
fold-of-cycles curves and regions incl. the bistable ones; --verify N checks N points of
every region by multi-start time integration. Writes atlas.nc, atlas.png, atlas.txt.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..analysis.bifurcation.atlas import HOPF_SCAN, PROBES
from ..cli import (
    UsageError,
    add_memory_arg,
    add_param_args,
    add_parser,
    add_progress_arg,
    check_workers,
    params_from_args,
    progress_wanted,
)
from .linear import _add_sweep_args, _sweep, parse_interval


def _cmd_hopf(args: argparse.Namespace) -> int:
    from ..analysis.bifurcation.continuation import ContinuationSettings
    from ..analysis.bifurcation.hopf_result import hopf_analysis

    if args.max_steps < 1:
        raise UsageError(f"--max-steps must be >= 1, got {args.max_steps}")
    if not 0 < args.h_max <= 1:
        raise UsageError(f"--h-max must be in (0, 1] (a fraction of the window), got {args.h_max:g}")
    model, values, kw = _sweep(args)
    settings = ContinuationSettings(h0=min(0.005, args.h_max), h_min=1e-7, h_max=args.h_max,
                                    max_steps=args.max_steps, tol=1e-11)
    t0 = time.perf_counter()
    res = hopf_analysis(model, values, kw["along"], kw["locate"], kw["p"], kw.get("locate_range"),
                        curves=not args.points_only, n_bracket=kw["n_bracket"], rtol=kw["rtol"],
                        neutral_tol=kw["neutral_tol"], settings=settings, progress=progress_wanted(args))
    dt = time.perf_counter() - t0
    out = Path(args.out)
    path = res.save(out)
    ax = res.plot()
    ax.figure.savefig(out / "hopf.png", dpi=150)
    print(f"{model.name}: " + "\n".join(res.summary()))
    print(f"in {dt:.3f} s; wrote {path.parent}/hopf_points.csv, hopf_curves.csv, hopf_special.csv, "
          f"hopf.json, hopf.png")
    failed = [c for c in res.curves if c.failed]
    if failed:
        print(f"nlgshimmy hopf: {len(failed)} curve(s) ended because a continuation step failed "
              f"(see the notes above; the curves are kept up to their last good point)",
              file=sys.stderr)
        return 1
    return 0


def register(sub) -> None:
    p = add_parser(sub, "hopf", help="Hopf points with criticality (l1) and two-parameter Hopf curves")
    _add_sweep_args(p)
    p.add_argument("--points-only", action="store_true",
                   help="only the Hopf points at the given values, no curve continuation")
    p.add_argument("--max-steps", type=int, default=400,
                   help="continuation steps per curve direction (default 400)")
    p.add_argument("--h-max", type=float, default=0.02,
                   help="largest continuation step as a fraction of the window (default 0.02)")
    add_progress_arg(p)
    p.set_defaults(func=_cmd_hopf)
    register_cycles(sub)


def _positive_int(value: int, option: str, low: int = 1) -> int:
    if value < low:
        raise UsageError(f"{option} must be >= {low}, got {value}")
    return value


#: --check: a stable cycle's runs settle if its slowest other Floquet multiplier leaves at most
#: this fraction of a disturbance after the run (|mu|^(t_end / T))
SETTLE_RESIDUAL = 0.01


def _cmd_cycles(args: argparse.Namespace) -> int:
    import numpy as np

    import nlgshimmy

    from ..analysis.bifurcation.cycles import CycleError, CycleSettings, cycle_branch
    from ..analysis.nonlinear.simulate import SimulationOptions, simulate
    from ..cli import output_folder
    from .nonlinear import check_no_set_of

    check_no_set_of(args.assignments, {args.free: "--at"})
    model = nlgshimmy.load(args.model)
    if args.free not in model.param_names:
        raise UsageError(f"--free {args.free!r} is not a parameter of {model.name}; its parameters "
                         f"are {model.param_names}")
    args.assignments = [*args.assignments, f"{args.free}={args.at}"]
    _, p = params_from_args(args, model)
    lo, hi = parse_interval(args.range_, "--range") if args.range_ else (-np.inf, np.inf)
    if not lo <= args.at <= hi:
        raise UsageError(f"--at {args.at:g} lies outside --range {lo:g}:{hi:g}")
    _positive_int(args.mesh_check, "--mesh-check", 0)
    try:
        settings = CycleSettings(ntst=args.ntst, ncol=args.ncol, max_steps=args.max_steps,
                                 h_max=args.h_max, h0=min(0.02, args.h_max),
                                 adapt=not args.fixed_mesh, mesh_tol=args.mesh_tol,
                                 ntst_max=max(args.ntst_max, args.ntst))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    out = output_folder(args.out)
    t0 = time.perf_counter()
    try:
        br = cycle_branch(model, p, args.free, start=args.start, lower=lo, upper=hi,
                          direction=1.0 if args.direction == "up" else -1.0, settings=settings,
                          progress=f"cycles in {args.free}" if progress_wanted(args) else False)
    except CycleError as exc:
        print(f"nlgshimmy cycles: error: {exc}", file=sys.stderr)
        return 1
    if args.mesh_check:
        from ..analysis.bifurcation.cycle_check import check_branch

        check_branch(model, br, args.mesh_check)
    dt = time.perf_counter() - t0
    overlay = None
    if args.check:
        # cycles that a run settles onto within --check-t-end: the slowest other multiplier's
        # residual after the run's periods, |mu|^(t_end / T), at most SETTLE_RESIDUAL (a fixed
        # bound on |mu| left out the gear's lightly damped cycles, |mu| 0.986-0.995 per period)
        periods = args.check_t_end / br.period
        settle = np.max(np.abs(br.multipliers[:, 1:]), axis=1) ** periods <= SETTLE_RESIDUAL
        stable = np.flatnonzero(br.stable & settle)
        if stable.size:
            pick = stable[np.linspace(0, stable.size - 1, min(args.check, stable.size)).astype(int)]
            vals, amps = [], {"psi": [], "delta": []}
            for i in pick:
                q = p.copy()
                q[model.param_names.index(args.free)] = br.parameter[i]
                # from a point of the cycle: where the equilibrium is stable too (a bistable
                # band) a run from the paper's small start settles on the equilibrium instead
                run = simulate(model, q, SimulationOptions(t_end=args.check_t_end, window=2.0),
                               x0=br.profiles[i, 0])
                if run.status != "ok":
                    continue
                x = run.x[:, run.window_mask()]
                vals.append(br.parameter[i])
                for s in amps:
                    if s in model.state_names:
                        amps[s].append(0.5 * np.ptp(x[model.state_index(s)]))
            overlay = (np.array(vals), {k: np.array(v) for k, v in amps.items() if v})
    br.save(out / "cycles.nc")
    br.plot(out / "cycles.png", overlay=overlay)
    print(br.summary())
    print(f"{len(br)} cycles in {dt:.2f} s; wrote {out}/cycles.nc, cycles.png")
    if args.check and (overlay is None or not len(overlay[0])):
        print(f"nlgshimmy cycles: --check {args.check}: no time integration overlaid: no stable cycle of "
              f"the branch settles within {args.check_t_end:g} s (its other Floquet multipliers "
              f"decay by less than {SETTLE_RESIDUAL:g} over the run), or none of those runs ended ok",
              file=sys.stderr)
    elif overlay is not None:
        k = model.state_index("psi")
        rel = [abs(br.amplitudes[np.argmin(abs(br.parameter - v)), k] / a - 1)
               for v, a in zip(overlay[0], overlay[1]["psi"], strict=True)]
        print(f"time integration ({args.check_t_end:g} s) at {len(rel)} stable cycles: psi "
              f"amplitudes differ by at most {100 * max(rel):.2f} %")
    if br.failed:
        print(f"nlgshimmy cycles: the branch ended '{br.status}': {br.message}; last good point "
              f"{br.last_good}", file=sys.stderr)
        return 1
    return 0


def check_atlas_size(model, n_slices: int, max_memory_mb: float) -> None:
    """The atlas's size guard: its region grid and slices' spectra, and two stored cycle
    branches per slice (the default settings of ``stability_atlas``)."""
    from ..analysis.bifurcation.cycles import DEFAULT_NCOL
    from ..analysis.linear.boundary import DEFAULT_BRACKETS
    from ..analysis.sizes import check_size, cycle_branch_bytes, spectra_bytes

    n_v = 200  # stability_atlas's region grid in V
    need = (spectra_bytes(model.n_states, model.n_params, n_slices * (n_v + DEFAULT_BRACKETS))
            + n_slices * 2 * cycle_branch_bytes(model.n_states, 30, DEFAULT_NCOL, 200))
    check_size(f"an atlas of {n_slices} slices", need, max_memory_mb, "give fewer --slices")


def check_map_matches(smap, model, p, path: str) -> None:
    """UsageError unless the map ``path`` was computed with this model (same name and content
    hash) and these parameters (every one but the swept V and Fz, to 1e-9 relative): drawn
    beneath the atlas, another model's map would read as this model's time integration."""
    import math

    attrs = smap.dataset.attrs
    if attrs.get("model") != model.name or attrs.get("model_hash") != model.hash:
        raise UsageError(f"--map {path}: computed with model {attrs.get('model')!r} (hash "
                         f"{str(attrs.get('model_hash'))[:12]}), not {model.name} ({model.hash[:12]}): "
                         f"the atlas draws a map of its own model only")
    differ = []
    for name, value in zip(model.param_names, p, strict=True):
        if name in ("V", "Fz"):
            continue
        stored = attrs.get(f"p_{name}")
        if stored is None or not math.isclose(float(stored), float(value), rel_tol=1e-9, abs_tol=1e-300):
            differ.append(f"{name} = {stored} in the map, {float(value):g} here")
    if differ:
        raise UsageError(f"--map {path}: computed with other parameters ({'; '.join(differ[:4])}"
                         f"{'; ...' if len(differ) > 4 else ''}): give the atlas the map's --params/--set")


def _cmd_atlas(args: argparse.Namespace) -> int:
    import numpy as np

    import nlgshimmy

    from ..analysis.bifurcation.atlas import stability_atlas
    from ..analysis.linear.boundary import stability_boundary
    from ..analysis.nonlinear.maps import ShimmyMap
    from ..cli import output_folder
    from .nonlinear import check_no_set_of

    check_no_set_of(args.assignments, {"V": "--v-range", "Fz": "--fz-range"})
    model = nlgshimmy.load(args.model)
    for name in ("V", "Fz"):
        if name not in model.param_names:
            raise UsageError(f"model {model.name} has no parameter {name}: the atlas is a (V, Fz) map")
    _, p = params_from_args(args, model)
    v_range = parse_interval(args.v_range, "--v-range")
    fz_range = parse_interval(args.fz_range, "--fz-range")
    if v_range[0] <= 0 or fz_range[0] < 0:
        raise UsageError("--v-range must be > 0 m/s and --fz-range >= 0 N")
    _positive_int(args.slices, "--slices", 2)
    check_atlas_size(model, args.slices, args.max_memory)
    check_workers(args.workers)
    _positive_int(args.hopf_scan, "--hopf-scan", 2)
    _positive_int(args.probes, "--probes", 0)
    _positive_int(args.verify, "--verify", 0)
    smap = None
    if args.map:
        try:
            smap = ShimmyMap.load(args.map)
        except (OSError, ValueError) as exc:
            raise UsageError(f"--map {args.map}: cannot read the map ({exc})") from None
        check_map_matches(smap, model, p, args.map)
    refs = {}
    if args.linear:
        lin = nlgshimmy.load("linear5")
        V = np.linspace(*v_range, 60)
        pl = lin.param_vector(**{n: float(v) for n, v in zip(model.param_names, p, strict=True)
                                 if n in lin.param_names})
        refs["linear model (linear5, eq. 27)"] = (V, stability_boundary(lin, V, p=pl).critical())
    out = output_folder(args.out)
    t0 = time.perf_counter()
    atlas = stability_atlas(model, p, v_range, fz_range, n_slices=args.slices,
                            workers=args.workers, shimmy_map=smap, references=refs,
                            progress=progress_wanted(args), hopf_scan=args.hopf_scan,
                            probes=args.probes, verify=args.verify)
    dt = time.perf_counter() - t0
    atlas.save(out / "atlas.nc")
    atlas.plot(out / "atlas.png")
    text = atlas.summary() + f"\ntotal {dt:.1f} s with {args.workers} worker(s)"
    (out / "atlas.txt").write_text(text + "\n")
    print(text)
    print(f"wrote {out}/atlas.nc, atlas.png, atlas.txt")
    failed = [c for c in atlas.hopf_curves if c.get("failed")]
    if failed:
        print(f"nlgshimmy atlas: {len(failed)} Hopf curve piece(s) ended because a continuation "
              f"step failed (see the notes)", file=sys.stderr)
        return 1
    if atlas.verification and atlas.verification["disagree"]:
        v = atlas.verification
        print(f"nlgshimmy atlas: {len(v['disagree'])} of {v['checked']} verified points disagree "
              f"with their region (listed above)", file=sys.stderr)
        return 1
    return 0


CYCLES_EXIT = """exit status:
  0    success (the branch ended at a Hopf point, the range or --max-steps)
  1    no cycle could be started (no Hopf point next to --at, a run that does not
       oscillate), or a continuation step failed: the branch is kept to its last good point
  2    usage or input error (bad option, parameter out of range, unreadable file)
  130  interrupted by Ctrl-C (SIGINT), 143 by SIGTERM"""


def register_cycles(sub) -> None:
    p = add_parser(sub, "cycles", epilog=CYCLES_EXIT,
                   help="a branch of limit cycles with Floquet stability (collocation)")
    p.add_argument("--model", required=True, help="model name (see `nlgshimmy models`)")
    p.add_argument("--free", default="V", help="the continued parameter (default V)")
    p.add_argument("--start", choices=("hopf", "simulation"), default="hopf",
                   help="start at the Hopf point next to --at (default) or at the settled run at --at")
    p.add_argument("--at", type=float, required=True,
                   help="value of the free parameter where the branch starts [SI]")
    p.add_argument("--range", dest="range_", metavar="lo:hi", default=None,
                   help="bounds of the free parameter [SI] (default unbounded)")
    p.add_argument("--direction", choices=("up", "down"), default="up",
                   help="first direction of a branch started from a run (default up)")
    p.add_argument("--ntst", type=int, default=40,
                   help="collocation mesh intervals, the least the adaptive mesh uses (default 40)")
    p.add_argument("--ntst-max", type=int, default=320,
                   help="the most mesh intervals the adaptive mesh may use (default 320)")
    p.add_argument("--mesh-tol", type=float, default=1e-4,
                   help="error estimate (in units of the cycle's amplitudes) above which the mesh "
                        "is adapted (default 1e-4)")
    p.add_argument("--fixed-mesh", action="store_true",
                   help="keep the uniform mesh of --ntst intervals (no adaptation)")
    p.add_argument("--mesh-check", type=int, default=4, metavar="N",
                   help="recompute N points and the folds on doubled meshes and report the largest "
                        "changes (default 4; 0: no check)")
    p.add_argument("--ncol", type=int, default=4, help="Gauss points per interval (default 4)")
    p.add_argument("--max-steps", type=int, default=100, help="continuation steps (default 100)")
    p.add_argument("--h-max", type=float, default=0.2, help="largest scaled step (default 0.2)")
    p.add_argument("--check", type=int, default=0, metavar="N",
                   help="overlay N time integrations at stable cycles of the branch (those a run "
                        "settles onto: the slowest other Floquet multiplier leaves <= 1 %% of a "
                        "disturbance after --check-t-end)")
    p.add_argument("--check-t-end", type=float, default=60.0,
                   help="simulated time of each --check run [s] (default 60)")
    add_param_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_progress_arg(p)
    p.set_defaults(func=_cmd_cycles)
    p = add_parser(sub, "atlas", help="stability atlas of a (V, Fz) window: Hopf and fold curves, regions")
    p.add_argument("--model", required=True, help="model name (see `nlgshimmy models`)")
    p.add_argument("--v-range", default="5:100", metavar="a:b", help="V window [m/s] (default 5:100)")
    p.add_argument("--fz-range", default="1e4:2e5", metavar="a:b",
                   help="Fz window [N] (default 1e4:2e5, the window of Figs. 12-14)")
    p.add_argument("--slices", type=int, default=12, help="Fz values with cycle branches (default 12)")
    p.add_argument("--workers", type=int, default=1, help="processes for the slices (default 1)")
    p.add_argument("--hopf-scan", type=int, default=HOPF_SCAN, metavar="N",
                   help=f"velocities of the Hopf boundary scan, besides both Fz edges (default "
                        f"{HOPF_SCAN})")
    p.add_argument("--probes", type=int, default=PROBES, metavar="N",
                   help=f"velocities per slice where settled runs from large disturbances look for "
                        f"cycle families no Hopf point reaches, besides next to each Hopf point "
                        f"(default {PROBES}; 0: cycles from Hopf points only)")
    p.add_argument("--verify", type=int, default=0, metavar="N",
                   help="check N grid points of every region by multi-start time integration "
                        "(small and large psi0, delta0); exit 1 if any disagrees (default 0: off)")
    p.add_argument("--map", default=None, metavar="MAP.nc",
                   help="a time-integration map (nlgshimmy map) of the window, drawn beneath")
    p.add_argument("--linear", action="store_true",
                   help="also draw the linear model's (linear5) stability boundary")
    add_memory_arg(p, "an atlas")
    add_param_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_progress_arg(p)
    p.set_defaults(func=_cmd_atlas)
