"""CLI of the bifurcation analysis: ``hopf``.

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
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..cli import UsageError, add_parser
from .linear import _add_sweep_args, _sweep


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
                        neutral_tol=kw["neutral_tol"], settings=settings, progress=sys.stderr.isatty())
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
    p.set_defaults(func=_cmd_hopf)
