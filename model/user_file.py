"""A user's own model: a Python file whose ``build()`` returns a :class:`SymbolicModel`.

``--model path/to/my_gear.py`` on the command line (and ``nlgshimmy.load("my_gear.py")``)
loads such a file. It is validated with errors that name the file and, where the fault is
in the file, the line: the file does not exist or does not import, it has no ``build``, its
``build()`` raises (e.g. undeclared symbols in the equations, unknown parameters) or returns
something else than a ``SymbolicModel``, or the model's name is not a C identifier or is a
built-in model's name. The built library is cached by content hash like the built-in
models (``nlgshimmy.codegen.build.ensure_built``); sympy is imported only when the file is.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import sys
import traceback
from pathlib import Path

#: a model name must be usable in C file names and symbols
NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class ModelFileError(ValueError):
    """A model file that cannot be loaded or does not define a valid model."""


def is_model_file(name: str) -> bool:
    """Whether ``--model`` names a file (``*.py`` or a path) rather than a built-in model."""
    return name.endswith(".py") or "/" in name or "\\" in name


def model_file_path(name: str) -> Path:
    """The resolved path of a model file, or ModelFileError if it is not a readable file."""
    path = Path(name).expanduser().resolve()
    if not path.is_file():
        raise ModelFileError(f"model file {name}: no such file (--model takes a built-in model "
                             f"name or a Python file whose build() returns a SymbolicModel)")
    if path.suffix != ".py":
        raise ModelFileError(f"model file {name}: must be a Python file ending in .py")
    return path


def _where(path: Path, exc: BaseException) -> str:
    """``FILE, line N`` of the innermost frame of ``exc`` inside the model file (else FILE)."""
    if isinstance(exc, SyntaxError) and exc.filename and Path(exc.filename).resolve() == path:
        return f"{path}, line {exc.lineno}"
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if Path(f.filename).resolve() == path]
    return f"{path}, line {frames[-1].lineno}" if frames else str(path)


def load_model_file(name: str | Path):
    """Import the model file ``name``, call its ``build()`` and return the checked SymbolicModel."""
    from . import REGISTRY
    from .symbolic import SymbolicModel

    path = model_file_path(str(name))
    module_name = f"_nlgshimmy_user_model_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # dataclasses and pickling look modules up by name
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:
        sys.modules.pop(module_name, None)
        raise ModelFileError(f"{_where(path, exc)}: syntax error: {exc.msg}") from None
    except Exception as exc:
        sys.modules.pop(module_name, None)
        raise ModelFileError(f"{_where(path, exc)}: importing the model file failed: "
                             f"{type(exc).__name__}: {exc}") from None
    build = getattr(module, "build", None)
    if not callable(build):
        raise ModelFileError(f"model file {path} defines no build() function; it must define "
                             f"`def build() -> SymbolicModel` (see examples/my_gear.py)")
    try:
        model = build()
    except Exception as exc:
        raise ModelFileError(f"{_where(path, exc)}: build() failed: {type(exc).__name__}: {exc}") from None
    if not isinstance(model, SymbolicModel):
        raise ModelFileError(f"build() in {path} returned {type(model).__name__}, not a "
                             f"nlgshimmy.model.symbolic.SymbolicModel")
    if not NAME_PATTERN.fullmatch(model.name):
        raise ModelFileError(f"model file {path}: model name {model.name!r} must be a C identifier "
                             f"(letters, digits, _; not starting with a digit)")
    if model.name in REGISTRY:
        raise ModelFileError(f"model file {path}: model name {model.name!r} is a built-in model's "
                             f"name; give your variant its own name")
    return model
