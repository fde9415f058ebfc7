"""Nonlinear time integration: simulation, response metrics, (V, Fz) maps and their sweep backends."""
