"""Bifurcation analysis on the compiled model functions (numpy/scipy only, no sympy).

* :mod:`.continuation`: generic pseudo-arclength predictor-corrector (any residual);
* :mod:`.hopf`: Hopf points with their first Lyapunov coefficient, and two-parameter
  Hopf curves with generalized-Hopf and double-Hopf points;
* :mod:`.collocation`, :mod:`.cycles`: limit cycles by orthogonal collocation, their
  Floquet multipliers and one-parameter branches with LPC / PD / NS points;
* :mod:`.cycle_folds`: folds of cycles in two parameters (edges of bistable regions);
* :mod:`.atlas`: the stability atlas of a (V, Fz) window.
"""
