"""Shimmy-damper design from the eigenvalue sensitivities (docs/design.md)."""

from .problem import DesignProblem, DesignVariable, Envelope, Margin, parse_objective
from .result import DesignResult
from .solve import SolveOptions, solve_design

__all__ = ["DesignProblem", "DesignResult", "DesignVariable", "Envelope", "Margin", "SolveOptions",
           "parse_objective", "solve_design"]
