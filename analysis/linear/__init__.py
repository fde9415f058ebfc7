"""Linear analysis at straight rolling: equilibria, eigenvalues, stability boundaries, sensitivities."""
