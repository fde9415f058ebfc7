"""Portable builds: the baseline library always exists, a run library for a CPU level the
loading machine lacks is never loaded, and a missing baseline is rebuilt."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from nlgshimmy.analysis.compiled import CompiledModel
from nlgshimmy.analysis.nonlinear import run_driver
from nlgshimmy.codegen import build, targets
from nlgshimmy.model.symbolic import StateInfo, SymbolicModel

pytestmark = pytest.mark.skipif(not targets.is_x86_64(), reason="CPU levels are x86-64's")
LEVEL = "x86-64-v4"


def _oscillator(name="level_oscillator") -> SymbolicModel:
    """psi'' + c psi' + k sin(psi) = 0 (a transcendental, so the kernels are in the run part)"""
    psi, psi_dot = sp.symbols("psi psi_dot", real=True)
    k, c, iz = sp.symbols("k_psi c_psi Iz", real=True)
    return SymbolicModel(name=name, description=name, family="nlg", states=(psi, psi_dot),
                         state_info=(StateInfo("psi", "rad", "angle"), StateInfo("psi_dot", "rad/s", "rate")),
                         params=(k, c, iz), mass=sp.eye(2),
                         forcing=sp.Matrix([psi_dot, -(k * sp.sin(psi) + c * psi_dot) / iz]))


def _run(model):
    s = run_driver.DriverSettings(t_end=2.0, rtol=1e-9, atol=np.full(2, 1e-12), max_steps=10**6,
                                  t_samples=np.linspace(0, 2, 201))
    p = np.array([4.0e4, 50.0, 100.0])
    return run_driver.run(model, p, np.array([0.5, 0.0]), s)


def _mapped(path: Path) -> bool:
    """is the library mapped into this process (Linux; elsewhere: not checked)"""
    maps = Path("/proc/self/maps")
    return maps.is_file() and str(path) in maps.read_text()


@pytest.fixture
def built(tmp_path, monkeypatch):
    """a model built with a run library for x86-64-v4 (whatever the building CPU is)"""
    monkeypatch.delenv(targets.ENV_TARGET, raising=False)
    monkeypatch.setattr(targets, "build_level", lambda cc: LEVEL)
    entry = build.ensure_built(_oscillator(), root=tmp_path)
    assert set(entry.targets) == {targets.BASELINE, LEVEL}
    assert entry.targets[LEVEL]["cflags"][-3:] == ["-march=x86-64-v4", "-mprefer-vector-width=512",
                                                   "-DNLG_TARGET_RANK=4"]
    return entry


def test_a_level_the_cpu_lacks_is_refused(built, monkeypatch):
    level_lib = Path(built.library).parent / built.targets[LEVEL]["library"]
    monkeypatch.setattr(targets, "cpu_rank", lambda lib: 3)  # an AVX2 machine without AVX-512
    m = CompiledModel(built)
    assert m.run_library_path == Path(built.library)
    res = _run(m)
    assert res.status == "ok" and res.t[-1] == 2.0
    assert not _mapped(level_lib), "the AVX-512 library was never opened"
    # a cap by the environment refuses it in the same way, on any CPU
    monkeypatch.undo()
    monkeypatch.setenv(targets.ENV_TARGET, "x86-64-v3")
    assert CompiledModel(built).run_library_path == Path(built.library)
    monkeypatch.setenv(targets.ENV_TARGET, "x86-64-v9")
    with pytest.raises(ValueError, match="NLGSHIMMY_TARGET"):
        targets.cap_rank()


def test_the_supported_level_is_used_and_gives_the_baseline_bits(built, monkeypatch):
    if targets.cpu_rank(Path(built.library)) < 4:
        pytest.skip("this CPU has no AVX-512")
    m = CompiledModel(built)
    assert m.run_library_path.name == built.targets[LEVEL]["library"]
    fast = _run(m)
    monkeypatch.setenv(targets.ENV_TARGET, "baseline")
    base = _run(CompiledModel(built))
    np.testing.assert_array_equal(fast.x, base.x)
    assert fast.counters == base.counters


def test_a_corrupted_level_library_is_not_loaded(built):
    level_lib = Path(built.library).parent / built.targets[LEVEL]["library"]
    level_lib.write_bytes(level_lib.read_bytes()[:-64] + b"\0" * 64)
    assert CompiledModel(built).run_library_path == Path(built.library)


def test_a_missing_baseline_is_rebuilt(built, tmp_path, monkeypatch):
    """Only a library for a level the machine lacks is left: refused, and the baseline rebuilt."""
    os.unlink(built.library)
    monkeypatch.setattr(targets, "build_level", lambda cc: targets.BASELINE)  # an SSE2-only machine
    entry = build.ensure_built(_oscillator(), root=tmp_path)
    assert entry.action == "built" and Path(entry.library).is_file()
    assert set(entry.targets) == {targets.BASELINE}
    assert json.loads((tmp_path / "level_oscillator" / "manifest.json").read_text())["targets"].keys() \
        == {targets.BASELINE}
    assert _run(CompiledModel(entry)).status == "ok"


def test_an_up_to_date_library_gains_this_machines_level(tmp_path, monkeypatch):
    """A library built under a cap (or on another machine) gets this CPU's run library later,
    compiled from the kept C without re-deriving."""
    monkeypatch.setenv(targets.ENV_TARGET, "baseline")
    entry = build.ensure_built(_oscillator("level_later"), root=tmp_path)
    assert set(entry.targets) == {targets.BASELINE}
    monkeypatch.delenv(targets.ENV_TARGET)
    monkeypatch.setattr(targets, "cpu_rank", lambda lib: 3)
    again = build.ensure_built(_oscillator("level_later"), root=tmp_path)
    assert again.action == "up-to-date" and set(again.targets) == {targets.BASELINE, "x86-64-v3"}
    assert (Path(again.library).parent / again.targets["x86-64-v3"]["library"]).is_file()
