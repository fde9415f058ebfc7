"""The ``nlgshimmy`` command line.

Each subcommand lives in the module that owns its concept and registers itself with a
``register(subparsers)`` function listed in ``COMMAND_MODULES``; this file holds only the
shared option handling (``--params``, ``--set``) and the dispatch.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .model.parameters import ParameterError, load_parameter_set, parse_assignments

#: modules with a ``register(subparsers)`` function, in help order
COMMAND_MODULES: list[str] = [
    "nlgshimmy.cli",
    "nlgshimmy.commands.nonlinear",
    "nlgshimmy.commands.linear",
    "nlgshimmy.commands.bifurcation",
    "nlgshimmy.commands.design",
    "nlgshimmy.commands.figures",
    "nlgshimmy.commands.fmu",
]


class UsageError(ValueError):
    """Bad command-line input (printed without a traceback)."""


#: what argparse takes for a negative number rather than an option: -1, -1.5, -.5, -1e5, -2.5E-3, -inf
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-inf$")


class Parser(argparse.ArgumentParser):
    """argparse with no option abbreviations (``--t-e`` is an error, not ``--t-end``) and with
    negative numbers in any float notation as values (``--fz -1e5`` reaches the range check)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER


def output_folder(path: str, option: str = "--out") -> Path:
    """Create the output folder ``path`` and check that files can be written in it, before any
    computing (UsageError naming ``option`` otherwise: an existing file, a read-only folder)."""
    import tempfile

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {path}: is an existing file, not a folder; give a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write to this folder "
                         f"({exc.strerror or type(exc).__name__})") from None
    return out


#: the exit codes of every command (README "Exit codes")
EXIT_CODES = """exit status:
  0    success (a run that diverged or hit a state limit is a result, not a failure)
  1    part of the result failed: runs or map points (no static equilibrium, integrator
       stopped inside the limits), a Hopf curve's continuation, or a design's margin or check
  2    usage or input error (bad option, parameter out of range, unreadable file, build error)
  130  interrupted by Ctrl-C (SIGINT), 143 by SIGTERM; a map keeps its finished points and
       running the same command again resumes"""

#: --model help text shared by every model command
MODEL_HELP = ("built-in model name (see `nlgshimmy models`) or the path of a model file whose "
              "build() returns a SymbolicModel, e.g. examples/my_gear.py")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default (unless it is unset/off or the help already says it); keeps
    the line breaks of a text that has them (the exit codes), wraps the others."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default in (None, False, [], argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action)


def add_parser(sub, name: str, epilog: str = EXIT_CODES, **kwargs) -> argparse.ArgumentParser:
    """A subcommand parser with the shared help formatter and the exit codes as epilog (or a
    command's own, more detailed ``epilog``)."""
    return sub.add_parser(name, formatter_class=HelpFormatter, epilog=epilog, **kwargs)


def add_param_args(parser: argparse.ArgumentParser) -> None:
    """The parameter options every model command takes."""
    parser.add_argument("--params", metavar="FILE.toml", default=None,
                        help="parameter set: a built-in name (e.g. seed-table1) or a TOML file "
                             "(default: the model's baseline set, Table 1)")
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                        dest="assignments", help="override one parameter (repeatable), SI units")


def add_memory_arg(parser: argparse.ArgumentParser, what: str) -> None:
    """``--max-memory MB``: the size guard of a grid command (checked before any work)."""
    from .analysis.sizes import DEFAULT_MAX_MEMORY_MB

    parser.add_argument("--max-memory", type=float, default=DEFAULT_MAX_MEMORY_MB, metavar="MB",
                        help=f"refuse {what} whose arrays would exceed this [MB] (default "
                             f"{DEFAULT_MAX_MEMORY_MB:g})")


def add_progress_arg(parser: argparse.ArgumentParser,
                     help: str = "no progress bar (shown on a terminal)") -> None:
    """``--no-progress``: no progress bar."""
    parser.add_argument("--no-progress", action="store_true", help=help)


def progress_wanted(args: argparse.Namespace) -> bool:
    """A progress bar on a terminal (stderr), unless ``--no-progress``."""
    import sys

    return sys.stderr.isatty() and not args.no_progress


def check_workers(workers: int, option: str = "--workers") -> None:
    """UsageError below 1; a note on stderr when ``workers`` exceeds the machine's cores."""
    import os

    if workers < 1:
        raise UsageError(f"{option} must be >= 1, got {workers}")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if workers > cores:
        print(f"note: {option} {workers} exceeds the {cores} core(s) this process may use: the "
              f"workers share them (no faster, {workers} x the memory of one)", file=sys.stderr)


def params_from_args(args: argparse.Namespace, model):
    """(ParameterSet, vector) for a CompiledModel from ``--params`` and ``--set``."""
    pset = model.parameters(args.params)
    overrides = parse_assignments(args.assignments)
    vec = model.param_vector(pset, **overrides)
    if overrides:
        pset = pset.with_values(**overrides)
    return pset, vec


#: at most this many values in an ``a:b:n`` range (the size guards check the grids they make)
MAX_RANGE_COUNT = 10**7


def parse_range(text: str, name: str) -> list[float]:
    """``a:b:n`` -> n values from a to b inclusive (a < b, 1 <= n <= MAX_RANGE_COUNT), with
    clear errors."""
    import numpy as np

    parts = text.split(":")
    if len(parts) != 3:
        raise UsageError(f"{name} expects a:b:n (start:stop:count), got {text!r}")
    try:
        a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise UsageError(f"{name} expects numbers a:b:n with integer n, got {text!r}") from None
    if not (np.isfinite(a) and np.isfinite(b)):
        raise UsageError(f"{name}: start and stop must be finite numbers, got {text!r}")
    if not 1 <= n <= MAX_RANGE_COUNT:
        raise UsageError(f"{name}: the count n = {n} is outside its valid range [1, {MAX_RANGE_COUNT:.0e}]")
    if n > 1 and not a < b:
        raise UsageError(f"{name}: empty or inverted range {a:g}:{b:g} (need start < stop)")
    return list(np.linspace(a, b, n)) if n > 1 else [a]


# --- regenerate / models -------------------------------------------------------------
def _cmd_regenerate(args: argparse.Namespace) -> int:
    from .codegen.build import ensure_built, generated_root
    from .model import model_names

    names = model_names() if args.all or not args.model else args.model
    root = generated_root()
    for name in names:
        t0 = time.perf_counter()
        entry = ensure_built(name, force=args.force)
        dt = time.perf_counter() - t0
        if entry.action == "built":
            t = entry.timings_s
            print(f"{name}: built {entry.hash[:12]} in {dt:.2f} s (derive {t['derive']:.2f} s, "
                  f"casadi {t['casadi']:.2f} s, C {t['generate']:.2f} s, gcc {t['compile']:.2f} s;"
                  f" {entry.c_bytes / 1024:.0f} kB of C)")
        else:
            print(f"{name}: up to date ({entry.hash[:12]}, checked in {dt * 1e3:.0f} ms)")
        if name != entry.model:  # a model file: its library lives under <root>/user/
            print(f"  model {entry.model}, library {entry.library}")
    print(f"generated folder: {root}")
    return 0


def _cmd_models(args: argparse.Namespace) -> int:
    """One line per built-in model from its manifest, without building anything (a model
    that is not built, or is stale, says so); a --model-file is loaded (built if needed)."""
    import nlgshimmy

    from .codegen.build import generated_root, read_manifest, source_fingerprint, stale_reason
    from .model import model_names

    root, fingerprint = generated_root(), source_fingerprint()

    def line(e, name: str, state: str) -> str:
        return (f"{e.model}{name} ({e.family}, hash {e.hash[:12]}, {state}): {len(e.state_names)} "
                f"states [{', '.join(e.state_names)}], {len(e.param_names)} parameters, outputs "
                f"[{', '.join(e.output_names)}]")

    unbuilt = []
    for name in model_names():
        entry = read_manifest(name, root)
        if entry is None:
            print(f"{name}: not built yet")
            unbuilt.append(name)
        elif not (reason := stale_reason(entry, fingerprint, None)):
            print(line(entry, "", "built"))
        else:
            print(line(entry, "", f"to be checked: {reason}"))
            unbuilt.append(name)
    for name in args.model_file:
        m = nlgshimmy.load(name)
        print(line(m.entry, f" from {name}", "built"))
    if unbuilt:
        print(f"not built or to be checked: {', '.join(unbuilt)}; each is derived (and compiled if its "
              f"equations changed) on first use, or now with `nlgshimmy regenerate` (generated folder: "
              f"{root})")
    return 0


def example_files() -> list[Path]:
    """The example model files and input data shipped in the package (``nlgshimmy examples``)."""
    pkg = Path(__file__).resolve().parent
    return [*sorted((pkg / "examples").glob("*.py")), pkg / "model" / "data" / "rollout_example.csv"]


def _cmd_examples(args: argparse.Namespace) -> int:
    import shutil

    files = example_files()
    if args.out is None:
        print("the examples shipped in this installation (copy them with `nlgshimmy examples --out DIR`):")
        for f in files:
            print(f"  {f}")
        return 0
    out = output_folder(args.out)
    for f in files:
        target = out / f.name
        if target.exists() and not args.force:
            raise UsageError(f"--out {args.out}: {target.name} exists already; use --force to replace it")
        shutil.copy2(f, target)
        print(f"wrote {target}")
    print(f"try: nlgshimmy boundary --model {out / 'my_gear.py'} --range 10:100:10 --out out/my_gear\n"
          f"     nlgshimmy simulate --model nonlinear5 --inputs {out / 'rollout_example.csv'} "
          f"--out out/rollout")
    return 0


def _cmd_params(args: argparse.Namespace) -> int:
    from .model.parameters import PARAMETER_COLUMNS, parameter_rows

    names = None
    if args.model:
        import nlgshimmy

        model = nlgshimmy.load(args.model)
        pset, _ = params_from_args(args, model)
        names, title = model.param_names, f"{model.name} ({model.family} family), set {pset.name}"
    else:
        pset = load_parameter_set(args.params or "seed-table1")
        overrides = parse_assignments(args.assignments)
        pset = pset.with_values(**overrides) if overrides else pset
        title = f"set {pset.name} ({pset.family} family)"
    rows = parameter_rows(pset, names)
    print(format_table(rows, PARAMETER_COLUMNS, args.format, title=title))
    return 0


def format_table(rows: list[dict[str, str]], columns: Sequence[str], fmt: str, title: str = "") -> str:
    """``rows`` as CSV, a Markdown table or aligned text (``fmt``: csv, md, text)."""
    if fmt == "csv":
        import csv
        import io

        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        return buf.getvalue().rstrip("\n")
    if fmt == "md":
        lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
        lines += ["| " + " | ".join(r[c].replace("|", "\\|") for c in columns) + " |" for r in rows]
        return "\n".join(([f"{title}", ""] if title else []) + lines)
    widths = {c: max(len(c), *(len(r[c]) for r in rows)) for c in columns}
    lines = ["  ".join(c.ljust(widths[c]) for c in columns).rstrip()]
    lines += ["  ".join(r[c].ljust(widths[c]) for c in columns).rstrip() for r in rows]
    return "\n".join(([title] if title else []) + lines)


def register(sub) -> None:
    p = add_parser(sub, "regenerate", help="derive, generate and compile models that are out of date")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--model", action="append", help="model name or model file (repeatable)")
    g.add_argument("--all", action="store_true", help="every registered model (default)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=_cmd_regenerate)
    p = add_parser(sub, "models", help="summarize every model and say which are built (builds nothing)")
    p.add_argument("--model-file", action="append", default=[], metavar="FILE.py",
                   help="also list the model of this file (repeatable)")
    p.set_defaults(func=_cmd_models)
    p = add_parser(sub, "examples", help="copy the example model files and input data to a folder "
                   "(without --out: print where they are installed)")
    p.add_argument("--out", default=None, metavar="DIR", help="folder to copy them into")
    p.add_argument("--force", action="store_true", help="replace files of the same name in --out")
    p.set_defaults(func=_cmd_examples)
    p = add_parser(sub, "params", help="list parameters: name, value, unit, valid range, meaning",
                   description="List the parameters of a set (default seed-table1), or those a "
                   "model uses (--model), with their values after --params/--set, SI units, valid "
                   "ranges and meanings.")
    p.add_argument("--model", default=None, help="only this model's parameters, in its order; "
                   + MODEL_HELP)
    p.add_argument("--format", choices=("text", "md", "csv"), default="text", help="table format")
    add_param_args(p)
    p.set_defaults(func=_cmd_params)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = Parser(prog="nlgshimmy", description="Nose-landing-gear shimmy prediction "
                    "(Rahmani & Behdinan): stability boundaries, sensitivities, nonlinear maps and "
                    "the paper's figures. `nlgshimmy COMMAND --help` lists a command's options with "
                    "their defaults.", formatter_class=HelpFormatter, epilog=EXIT_CODES)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for mod in COMMAND_MODULES:
        importlib.import_module(mod).register(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, delivered like Ctrl-C (SIGINT) so that interrupted work is kept the same way."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated(f"signal {signum}")


def interrupt_exit_code(exc: BaseException) -> int:
    """128 + the signal number: 143 for SIGTERM, 130 for Ctrl-C (SIGINT)."""
    return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)


class _StderrHandler(logging.StreamHandler):
    """Writes to the current ``sys.stderr`` (which may be replaced after set-up)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


def _show_build_messages() -> None:
    """What is being derived / compiled goes to stderr (``nlgshimmy`` logger, INFO)."""
    log = logging.getLogger("nlgshimmy")
    if not log.handlers:
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import threading

    handle_term = sys.platform != "win32" and threading.current_thread() is threading.main_thread()
    # SIGTERM (kill, a batch system's stop) is handled like Ctrl-C: finished work is kept
    old_term = signal.signal(signal.SIGTERM, _raise_terminated) if handle_term else None
    try:
        return _run(args)
    finally:
        if handle_term:
            signal.signal(signal.SIGTERM, old_term)


def _run(args: argparse.Namespace) -> int:
    from .analysis.compiled import LibraryError
    from .analysis.linear.equilibrium import EquilibriumError
    from .analysis.sizes import SizeLimitError
    from .codegen.build import BuildError
    from .model.user_file import ModelFileError

    _show_build_messages()
    try:
        return int(args.func(args) or 0)
    except (ParameterError, UsageError, BuildError, LibraryError, EquilibriumError, ModelFileError,
            SizeLimitError, KeyError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"nlgshimmy {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"nlgshimmy {args.command}: error: out of memory; make the grid smaller (the "
              f"--max-memory guard of grid commands estimates their arrays before starting)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"nlgshimmy {args.command}: interrupted", file=sys.stderr)
        return interrupt_exit_code(exc)
    except BrokenPipeError:  # output piped into e.g. `head`, which closed the pipe: not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0


if __name__ == "__main__":
    sys.exit(main())
