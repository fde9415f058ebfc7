"""Bifurcation analysis on the compiled model functions (numpy/scipy only, no sympy).

* :mod:`.continuation`: generic pseudo-arclength predictor-corrector (any residual);
* :mod:`.hopf`: Hopf points with their first Lyapunov coefficient, and two-parameter
  Hopf curves with generalized-Hopf and double-Hopf points.
"""
