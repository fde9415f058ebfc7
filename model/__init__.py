"""Symbolic models (sympy only; never imports casadi).

``get_model(name)`` builds a :class:`SymbolicModel` by name. Models are registered here as
``name -> "module:function"`` and imported lazily, so that ``nlgshimmy.model.parameters``
can be used without importing sympy.
"""

from __future__ import annotations

import importlib

#: name -> "module:builder" (relative to this package)
REGISTRY: dict[str, str] = {
    "linear5": "linear5:build",
    "nonlinear5": "nonlinear5:build",
    "somieski1997": "somieski:build",
    "nonlinear9": "nonlinear9:build_nonlinear9",
    "coulomb9": "nonlinear9:build_coulomb9",
    "nonlinear9_contact": "nonlinear9:build_nonlinear9_contact",
    "coulomb9_contact": "nonlinear9:build_coulomb9_contact",
}

_cache: dict = {}


def model_names() -> list[str]:
    return list(REGISTRY)


def get_model(name: str):
    """The named :class:`~nlgshimmy.model.symbolic.SymbolicModel` (built once per process)."""
    if name not in REGISTRY:
        raise KeyError(f"unknown model {name!r}; known models: {model_names()}")
    if name not in _cache:
        mod, fn = REGISTRY[name].split(":")
        builder = getattr(importlib.import_module(f"{__name__}.{mod}"), fn)
        _cache[name] = builder()
    return _cache[name]
