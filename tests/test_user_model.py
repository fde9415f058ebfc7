"""A user's own model file (``--model path/to/file.py``): end to end through the CLI, the
content-hash cache and its no-op fast path, and a clear error for each way a file can be wrong."""

from __future__ import annotations

import json
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

import nlgshimmy
from nlgshimmy.analysis.linear.boundary import stability_boundary
from nlgshimmy.cli import main
from nlgshimmy.codegen import build as build_mod
from nlgshimmy.model import user_file

EXAMPLE = Path(nlgshimmy.__file__).parent / "examples" / "my_gear.py"


def test_example_end_to_end(tmp_path, capsys, compiled):
    """regenerate, boundary and simulate on examples/my_gear.py; its linearization equals
    nonlinear5's (same slope of the tyre force at lambda = 0), its limit cycle does not."""
    assert main(["regenerate", "--model", str(EXAMPLE)]) == 0
    assert "my_gear" in capsys.readouterr().out
    assert main(["boundary", "--model", str(EXAMPLE), "--range", "20:100:3", "--out",
                 str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "boundary.csv").is_file()
    assert main(["simulate", "--model", str(EXAMPLE), "--velocity", "60", "--fz", "1e5",
                 "--out", str(tmp_path / "s")]) == 0
    mine = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert mine["model"] == "my_gear" and mine["status"] == "ok"
    assert main(["simulate", "--model", "nonlinear5", "--velocity", "60", "--fz", "1e5",
                 "--out", str(tmp_path / "s5")]) == 0
    theirs = json.loads((tmp_path / "s5" / "metrics.json").read_text())
    assert abs(mine["delta_amp"] - theirs["delta_amp"]) > 0.01 * theirs["delta_amp"]

    m, n5 = nlgshimmy.load(str(EXAMPLE)), compiled("nonlinear5")
    assert m.name == "my_gear" and m.hash != n5.hash
    V = np.array([20.0, 60.0, 100.0])
    a = stability_boundary(m, V, p=m.param_vector()).critical()
    b = stability_boundary(n5, V, p=n5.param_vector()).critical()
    np.testing.assert_allclose(a, b, rtol=1e-6)


def test_models_lists_a_model_file(capsys):
    assert main(["models", "--model-file", str(EXAMPLE)]) == 0
    assert f"my_gear from {EXAMPLE}" in capsys.readouterr().out


def test_cache_fast_path_and_rebuild(tmp_path, monkeypatch):
    """Same bytes: the file is not even imported; a comment edit re-derives to the same hash
    (no build); an equation edit builds under a new hash."""
    src = tmp_path / "gear_copy.py"
    shutil.copy(EXAMPLE, src)
    root = tmp_path / "gen"
    first = build_mod.ensure_built(str(src), root=root)
    assert first.action == "built" and Path(first.library).is_relative_to(root / "user")

    def refuse(*_a, **_k):
        raise AssertionError("the model file was imported on the no-op path")

    with monkeypatch.context() as mp:
        mp.setattr(user_file, "load_model_file", refuse)
        assert build_mod.ensure_built(str(src), root=root).action == "up-to-date"
    src.write_text(src.read_text() + "\n# a comment\n")
    again = build_mod.ensure_built(str(src), root=root)
    assert again.action == "up-to-date" and again.hash == first.hash
    src.write_text(src.read_text().replace("7 * Fz", "6 * Fz"))
    changed = build_mod.ensure_built(str(src), root=root)
    assert changed.action == "built" and changed.hash != first.hash


MODEL_HEAD = """\
import sympy as sp
from nlgshimmy.model.symbolic import StateInfo, SymbolicModel
"""

BAD_FILES = {
    "no_build": ("x = 1\n", "defines no build() function"),
    "wrong_type": ("def build():\n    return 42\n",
                   "returned int, not a nlgshimmy.model.symbolic.SymbolicModel"),
    "import_error": ("import os\n\nimport no_such_module_xyz\n", "line 3: importing the model file failed: "
                     "ModuleNotFoundError"),
    "syntax": ("def build(:\n    pass\n", "line 1: syntax error"),
    "undeclared": (MODEL_HEAD + textwrap.dedent("""\
        def build():
            x, v, q = sp.symbols("x v q", real=True)
            k, I = sp.symbols("k_psi Iz", real=True)
            return SymbolicModel(
                name="osc", description="", family="nlg", states=(x, v),
                state_info=(StateInfo("x", "rad", ""), StateInfo("v", "rad/s", "")), params=(k, I),
                mass=sp.eye(2), forcing=sp.Matrix([v, -k * x / I - q * v]))
        """), "line 6: build() failed: ValueError: osc: forcing has undeclared symbols ['q']"),
    "unknown_param": (MODEL_HEAD + textwrap.dedent("""\
        def build():
            x, v = sp.symbols("x v", real=True)
            k = sp.Symbol("stiffness", real=True)
            return SymbolicModel(
                name="osc", description="", family="nlg", states=(x, v),
                state_info=(StateInfo("x", "rad", ""), StateInfo("v", "rad/s", "")), params=(k,),
                mass=sp.eye(2), forcing=sp.Matrix([v, -k * x]))
        """), "parameters ['stiffness'] not in family nlg"),
    "builtin_name": ("from nlgshimmy.model import nonlinear5\n\n\ndef build():\n"
                     "    return nonlinear5.build()\n",
                     "is a built-in model's name"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_model_file_is_a_clear_error(case, tmp_path, capsys):
    text, expected = BAD_FILES[case]
    path = tmp_path / f"{case}.py"
    path.write_text(text)
    assert main(["simulate", "--model", str(path), "--velocity", "30", "--fz", "5e4",
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and expected in err, err
    assert "Traceback" not in err


def test_missing_model_file(tmp_path, capsys):
    assert main(["boundary", "--model", str(tmp_path / "nope.py"), "--values", "30",
                 "--out", str(tmp_path / "o")]) == 2
    assert "nope.py: no such file" in capsys.readouterr().err
