"""Axis helpers shared by every figure: parameter labels with units, pyplot-free axes.

Imports only the parameter tables, so result objects anywhere in ``analysis`` can plot
through it without import cycles.
"""

from __future__ import annotations

from ...model.parameters import FAMILIES


def param_unit(name: str, family: str | None = None) -> str:
    """Unit of parameter ``name`` from its family's table (first family that has it if None)."""
    tables = [FAMILIES[family]] if family in FAMILIES else list(FAMILIES.values())
    for specs in tables:
        for s in specs:
            if s.name == name:
                return s.unit
    return ""


def unit_label(name: str, model: str = "", suffix: str = "") -> str:
    """Axis label 'name [unit]' from the parameter tables."""
    unit = param_unit(name)
    return f"{name}{suffix} [{unit}]" if unit else name + suffix


def set_param_axis(ax, which: str, name: str, suffix: str = "") -> None:
    """Label the x or y axis of ``ax`` as parameter ``name``; forces [N] are shown in kN."""
    from matplotlib.ticker import FuncFormatter

    axis = ax.xaxis if which == "x" else ax.yaxis
    unit = param_unit(name)
    if unit == "N":
        axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v / 1e3:g}"))
        unit = "kN"
    axis.set_label_text(f"{name}{suffix} [{unit}]" if unit else name + suffix)


def new_axes(figsize: tuple[float, float] = (6.4, 4.4)):
    """A fresh axes on a pyplot-free Figure (save with ``ax.figure.savefig``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig.add_subplot()
