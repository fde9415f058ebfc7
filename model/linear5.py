"""``linear5``: the seed's linear 5th-order model, eqs. (20)-(27) with the OCR repairs.

x_dot = A x with x = (psi, psi_dot, delta, delta_dot, lambda). Eq. (27) as printed is
garbled; repaired as in docs/model.md: e_eff everywhere for e, row 4's last entry
``-Fz (k_alpha sin(phi) + 7 k_lambda (e_eff sin(phi) + l_g cos(phi))) / (I_x L)`` (the
OCR dropped e_eff; eq. 25 implies it), l_g = lg0.
"""

from __future__ import annotations

import sympy as sp

from .gear import effective_caster
from .nonlinear5 import PARAMS, STATE_INFO
from .symbolic import SymbolicModel, param_symbols


def state_matrix(p: dict[str, sp.Symbol]) -> sp.Matrix:
    """The corrected eq. (27) state matrix A."""
    V, Fz, phi, L = p["V"], p["Fz"], p["phi"], p["L"]
    Iz, Ix, lg = p["Iz"], p["Ix"], p["lg0"]
    ka, kl, cl = p["k_alpha"], p["k_lambda"], p["c_lambda"]
    ee = effective_caster(p["e"], p["R"], phi)
    s, c = sp.sin(phi), sp.cos(phi)
    return sp.Matrix([
        [0, 1, 0, 0, 0],
        [(-p["k_psi"] + Fz * ee * c * s) / Iz, (-p["c_psi"] - cl / V * c) / Iz, 0, 0,
         -Fz * (ka + 7 * ee * kl) * c / (Iz * L)],
        [0, 0, 0, 1, 0],
        [Fz * ee * c**2 / Ix, -cl * s / (Ix * V), -p["k_delta"] / Ix, -p["c_delta"] / Ix,
         -Fz * (ka * s + 7 * kl * (ee * s + lg * c)) / (Ix * L)],
        [V * c, (ee - p["h"]) * c, 0, lg, -V / L],
    ])


def build() -> SymbolicModel:
    p = param_symbols(PARAMS)
    x = tuple(sp.Symbol(s.name, real=True) for s in STATE_INFO)
    A = state_matrix(p)
    return SymbolicModel(
        name="linear5",
        description="linear 5th-order NLG (seed Case 1, eq. 27 repaired)",
        family="nlg",
        states=x,
        state_info=STATE_INFO,
        params=tuple(p[n] for n in PARAMS),
        mass=sp.eye(5),
        forcing=A * sp.Matrix(x),
        outputs={"e_eff": effective_caster(p["e"], p["R"], p["phi"])},
        output_units={"e_eff": "m"},
        output_descriptions={"e_eff": "effective (ground) caster length"},
        notes="Linear: the Jacobian is A for every state.",
    )
