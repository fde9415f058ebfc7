"""Instruction counts of generated run-routine calls, independent of the machine's load.

``run_instructions(model, V, Fz, **options)`` runs one simulation (``batch_instructions(model,
points, **options)``: the points [(V, Fz), ...] in SIMD lanes, ``simulate_many``) in a fresh Python process
under ``valgrind --tool=callgrind`` with collection switched on only inside ctypes' foreign
calls (``--toggle-collect=ffi_call*``): that is the generated run routine (``nlg_run`` and
everything it calls, libm included), not Python, CasADi or numpy. valgrind hides AVX-512
from the program, so the library measured is the highest run library up to x86-64-v3 (or the
baseline). Returns None where valgrind is not installed. Takes ~10x the run's time plus the
interpreter's start-up under valgrind (~30-60 s).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = r"""
import json, sys
import nlgshimmy
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions, simulate
a = json.loads(sys.argv[1])
m = nlgshimmy.load(a["model"])
if "points" in a:
    from nlgshimmy.analysis.nonlinear.simulate import simulate_many
    P = [m.param_vector(V=v, Fz=f) for v, f in a["points"]]
    rs = simulate_many(m, P, SimulationOptions(**a["options"]), outputs=a.get("outputs"))
else:
    rs = [simulate(m, m.param_vector(V=a["V"], Fz=a["Fz"]), SimulationOptions(**a["options"]))]
counters = {k: sum(r.counters[k] for r in rs) for k in rs[0].counters}
print(json.dumps({"library": m.run_library_path.name, **counters}))
"""


def run_instructions(model: str, V: float, Fz: float, **options) -> dict | None:
    """{"instructions": ..., "library": ..., counters...} of one run, or None without valgrind."""
    return _counted({"model": model, "V": V, "Fz": Fz, "options": options})


def batch_instructions(model: str, points: list[tuple[float, float]], outputs: list[str] | None = None,
                       **options) -> dict | None:
    """As :func:`run_instructions` for the runs at points [(V [m/s], Fz [N]), ...] in SIMD
    lanes (valgrind: the lanes of the measured library, 8 at x86-64-v3); counters summed.
    ``outputs``: the outputs the runs keep (``simulate_many``'s argument; None: all)."""
    return _counted({"model": model, "points": [list(map(float, p)) for p in points], "options": options,
                     "outputs": outputs})


def _counted(job: dict) -> dict | None:
    if shutil.which("valgrind") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        arg = json.dumps(job)
        res = subprocess.run(["valgrind", "--tool=callgrind", "--toggle-collect=ffi_call*",
                              f"--callgrind-out-file={out}", sys.executable, "-c", _CHILD, arg],
                             capture_output=True, text=True)
        m = re.search(r"Collected : (\d+)", res.stderr)
        if res.returncode != 0 or m is None:
            raise RuntimeError(f"callgrind run failed:\n{res.stderr[-2000:]}")
        return {"instructions": int(m.group(1)), **json.loads(res.stdout.strip().splitlines()[-1])}
