"""``somieski1997``: Somieski's 3rd-order linear nose-gear shimmy model.

Source: G. Somieski, "Shimmy analysis of a simple aircraft nose landing gear model using
different mathematical methods", Aerospace Science and Technology 1(8), 545-555 (1997).
States x = (psi, psi_dot, y): swivel (torsion) angle of the gear about its vertical axis,
its rate, and the lateral deflection y of the tyre's leading contact point (elastic string).
Parameters are his symbols, in *his sign convention*: the spring c, the damper k and the
tread-width moment kappa enter the right-hand side, so a restoring spring is c < 0 and a
damper k < 0. Equations (docs/linear_analysis.md derives them):

* Moment balance about the swivel axis, the tyre loads acting at the caster e behind it::

      Iz psi'' = c psi + k psi' + M_z(alpha) - e F_y(alpha) + (kappa / V) psi'

  with the slip angle of the string alpha = y / sigma (linearized arctan), the side force
  F_y = cF_alpha Fz alpha and the aligning moment M_z = cM_alpha Fz alpha. The e F_y term
  is the side force's moment about the swivel axis; (kappa/V) psi' is the tread-width
  (turn-slip) moment of a yawing wheel, vanishing with speed as 1/V.
* Elastic-string kinematics of the leading contact point, a distance (e - a) behind the
  swivel axis (a = half contact length): its ground-lateral velocity V psi + (e - a) psi'
  stretches the string, which relaxes over the relaxation length sigma::

      y' = V psi + (e - a) psi' - (V / sigma) y

The model is linear (the published nonlinear variant saturates F_y and M_z); its
straight-rolling equilibrium is x = 0 for every parameter value.
"""

from __future__ import annotations

import sympy as sp

from .symbolic import StateInfo, SymbolicModel, param_symbols

PARAMS = ("V", "a", "e", "Iz", "Fz", "c", "cF_alpha", "cM_alpha", "k", "kappa", "sigma")

STATE_INFO = (
    StateInfo("psi", "rad", "swivel (torsion) angle of the gear about its vertical axis"),
    StateInfo("psi_dot", "rad/s", "swivel rate"),
    StateInfo("y", "m", "lateral deflection of the tyre's leading contact point"),
)


def tyre_loads(y: sp.Expr, p: dict[str, sp.Symbol]) -> tuple[sp.Expr, sp.Expr]:
    """Linear side force F_y [N] and aligning moment M_z [N m] for slip angle y/sigma."""
    alpha = y / p["sigma"]
    return p["cF_alpha"] * p["Fz"] * alpha, p["cM_alpha"] * p["Fz"] * alpha


def equations(x: tuple[sp.Symbol, ...], p: dict[str, sp.Symbol]) -> sp.Matrix:
    """x_dot for x = (psi, psi_dot, y) in Somieski's sign convention."""
    psi, psi_dot, y = x
    F_y, M_z = tyre_loads(y, p)
    moment = (p["c"] * psi + p["k"] * psi_dot + M_z - p["e"] * F_y
              + p["kappa"] / p["V"] * psi_dot)
    y_rate = p["V"] * psi + (p["e"] - p["a"]) * psi_dot - p["V"] / p["sigma"] * y
    return sp.Matrix([psi_dot, moment / p["Iz"], y_rate])


def build() -> SymbolicModel:
    p = param_symbols(PARAMS)
    x = tuple(sp.Symbol(s.name, real=True) for s in STATE_INFO)
    F_y, M_z = tyre_loads(x[2], p)
    return SymbolicModel(
        name="somieski1997",
        description="Somieski (1997) 3rd-order linear nose-gear shimmy model (psi, psi_dot, y)",
        family="somieski",
        states=x,
        state_info=STATE_INFO,
        params=tuple(p[n] for n in PARAMS),
        mass=sp.eye(3),
        forcing=equations(x, p),
        outputs={"alpha": x[2] / p["sigma"], "F_y": F_y, "M_z": M_z},
        output_units={"alpha": "rad", "F_y": "N", "M_z": "N m"},
        output_descriptions={"alpha": "tyre slip angle, y / sigma", "F_y": "lateral tyre force",
                             "M_z": "self-aligning moment of the tyre"},
        default_parameter_set="somieski1997",
        notes="Linear; straight rolling x = 0 is an equilibrium for every V, Fz.",
    )
