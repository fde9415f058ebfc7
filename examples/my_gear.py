"""A user's own gear model: ``nonlinear5`` (the paper's Case 2) with a linear tyre restoring
force instead of eq. (6).

Eq. (6) saturates, F = Fz k_lambda atan(7 lambda/L) cos(0.95 atan(7 lambda/L)); this
variant keeps only its slope at lambda = 0, F = 7 Fz k_lambda lambda / L. Both have the
same linearization at straight rolling (so the same linear stability boundary), but without
the saturation the shimmy limit cycles differ (e.g. delta 0.025 instead of 0.027 rad at
V = 60 m/s, Fz = 100 kN). Use it with every model command::

    nlgshimmy regenerate --model examples/my_gear.py
    nlgshimmy boundary --model examples/my_gear.py --range 10:100:10 --out out/my_gear
    nlgshimmy simulate --model examples/my_gear.py --velocity 60 --fz 1e5 --out out/my_gear_sim

The file only needs a ``build()`` that returns a ``SymbolicModel`` whose parameters belong
to a known family (here ``nlg``: ``nlgshimmy params`` lists them).
"""

from nlgshimmy.model import nonlinear5


def linear_restoring_force(lam, L, Fz, k_lambda):
    """Lateral tyre force [N]: the small-slip slope of eq. (6), without its saturation."""
    return 7 * Fz * k_lambda * lam / L


def build():
    return nonlinear5.build(name="my_gear",
                            description="nonlinear5 with a linear tyre restoring force (no eq. 6 saturation)",
                            restoring_force=linear_restoring_force)
