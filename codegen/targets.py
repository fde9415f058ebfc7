"""CPU target levels of a model library's run part, and which library a machine may load.

Every model has a *baseline* library (all functions and the run routine, compiled for the
architecture's baseline: x86-64 = SSE2), which runs on any CPU of the architecture. On x86-64
the build adds a *run library* for the building machine's best level, ``x86-64-v3`` (AVX2,
FMA) or ``x86-64-v4`` (AVX-512 F/BW/DQ/VL): the run part (the generated functions the run
routine calls, the emitted right-hand side and the run driver) compiled with ``-march=LEVEL``.
A machine loads the highest level listed in the manifest that its CPU supports; a library for
a level it lacks is never loaded (a dask worker on an older CPU uses the baseline). The CPU's
level is read by the baseline library's ``nlg_cpu_level()`` (the compiler's
``__builtin_cpu_supports``, which also checks that the OS enables the vector state).

``$NLGSHIMMY_TARGET`` (``baseline``, ``x86-64-v3``, ``x86-64-v4``) caps the level for builds
and loads, e.g. to build and run only the baseline on a heterogeneous cluster.

All run parts compile with ``-ffp-contract=off``, so that no level fuses a multiply and an add
that another level rounds twice: the emitted right-hand side gives the same bits at every
level (tests/test_targets.py).
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
import subprocess
import tempfile
from pathlib import Path

ENV_TARGET = "NLGSHIMMY_TARGET"
#: nlg_cpu_level() and nlg_target_rank(), compiled into every library
CPU_LEVEL_C = Path(__file__).resolve().parent / "cpu_level.c"
BASELINE = "baseline"
#: level -> (extra compiler flags, rank); the ranks are the psABI's level numbers
LEVELS: dict[str, tuple[tuple[str, ...], int]] = {
    BASELINE: ((), 0),
    "x86-64-v3": (("-march=x86-64-v3",), 3),
    # 512-bit vectors for the lane right-hand side (the compiler's default prefers 256): 8 lanes
    # in one register, 3.2x the scalar f per point against 2.4x with 256-bit halves
    "x86-64-v4": (("-march=x86-64-v4", "-mprefer-vector-width=512"), 4),
}

_PROBE = r"""
#include <stdio.h>
int nlg_cpu_level(void);
int main(void) { printf("%d\n", nlg_cpu_level()); return 0; }
"""


def is_x86_64() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64")


def flags(level: str) -> tuple[str, ...]:
    return LEVELS[level][0]


def rank(level: str) -> int:
    return LEVELS[level][1]


def cap_rank() -> int:
    """The highest rank ``$NLGSHIMMY_TARGET`` allows (no cap: 99)."""
    value = os.environ.get(ENV_TARGET, "").strip()
    if not value or value == "auto":
        return 99
    if value not in LEVELS:
        raise ValueError(f"{ENV_TARGET}={value!r}: valid values are auto, {', '.join(LEVELS)}")
    return rank(value)


def best_level(cpu_rank: int) -> str:
    """The highest level of LEVELS whose rank is <= cpu_rank and the cap (baseline elsewhere
    than on x86-64)."""
    limit = min(cpu_rank, cap_rank())
    if not is_x86_64():
        return BASELINE
    return max((lv for lv in LEVELS if rank(lv) <= limit), key=rank)


@functools.lru_cache(maxsize=4)
def _probe_rank(cc: str, source: str) -> int:
    """The building machine's level, by compiling and running the driver's probe."""
    if not is_x86_64():
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "probe"
        main = Path(tmp) / "main.c"
        main.write_text(_PROBE)
        res = subprocess.run([cc, "-O1", "-o", str(exe), str(main), source],
                             capture_output=True, text=True)
        if res.returncode != 0:
            return 0
        out = subprocess.run([str(exe)], capture_output=True, text=True)
        try:
            return int(out.stdout.strip())
        except ValueError:
            return 0


def build_level(cc: str) -> str:
    """The level to build the run library for on this machine (baseline: none extra)."""
    return best_level(_probe_rank(cc, str(CPU_LEVEL_C)))


def cpu_rank(baseline_library: Path) -> int:
    """The loading machine's level, from the baseline library's ``nlg_cpu_level()``."""
    try:
        lib = ctypes.CDLL(str(baseline_library))
        fn = lib.nlg_cpu_level
    except (OSError, AttributeError):
        return 0
    fn.restype = ctypes.c_int
    return int(fn())


def loadable(level: str, baseline_library: Path) -> bool:
    """May this machine load a library of ``level``?"""
    return rank(level) <= min(cpu_rank(baseline_library), cap_rank())
