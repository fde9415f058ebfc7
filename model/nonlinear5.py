"""``nonlinear5``: the seed's Case 2 (Thota et al. 2008 lineage) 5th-order NLG model.

States (psi, psi_dot, delta, delta_dot, lambda). Torsion psi and lateral bending delta
of a raked strut of fixed length l_g = lg0, a stretched-string tyre (eqs. 4-7) and the
vertical force Fz; every tyre and vertical load acts at the contact patch and enters by
virtual work (see ``gear.py``), so the moment arms are the exact kinematic ones rather
than the paper's hand-projected ones (differences to eq. 27: docs/model.md).
"""

from __future__ import annotations

import sympy as sp
from sympy.physics.vector import dynamicsymbols

from . import gear, tyre
from .symbolic import StateInfo, SymbolicModel, assemble_lagrange, param_symbols

PARAMS = ("V", "Fz", "lg0", "phi", "e", "R", "Iz", "Ix", "k_psi", "k_delta", "c_psi",
          "c_delta", "L", "h", "k_alpha", "alpha_m", "k_lambda", "c_lambda")

STATE_INFO = (
    StateInfo("psi", "rad", "torsion of the strut end about the strut axis"),
    StateInfo("psi_dot", "rad/s", "torsion rate"),
    StateInfo("delta", "rad", "lateral rotation of the strut end about the roll axis"),
    StateInfo("delta_dot", "rad/s", "lateral rotation rate"),
    StateInfo("lambda", "m", "lateral deflection of the tyre's leading contact point"),
)

NAMES = {"psi": ("psi", "psi_dot"), "delta": ("delta", "delta_dot")}


def tyre_loads(kin: gear.GearKinematics, lam, psi_dot, p, Fz_normal, restoring_force=None):
    """Contact force and ground-normal moment of the stretched-string tyre; ``restoring_force``
    (lam, L, Fz, k_lambda) -> F [N] replaces eq. (6) (:func:`tyre.restoring_force`) if given."""
    F_lat = (restoring_force or tyre.restoring_force)(lam, p["L"], Fz_normal, p["k_lambda"])
    M_a = tyre.aligning_moment(lam, p["L"], Fz_normal, p["k_alpha"], p["alpha_m"])
    M_d = tyre.tread_damping(psi_dot, p["V"], p["c_lambda"])
    force = F_lat * kin.lateral + Fz_normal * kin.N.z
    moment = -(M_a + M_d) * kin.N.z
    return force, moment


def tyre_rate(kin: gear.GearKinematics, lam, p):
    """Eq. (4) in kinematic form: lambda' = -V/L lambda + V sin(heading) - v_lead . n."""
    return (-p["V"] / p["L"] * lam + p["V"] * kin.sin_heading
            - kin.leading_velocity().dot(kin.lateral))


def build(name: str = "nonlinear5", description: str = "", restoring_force=None) -> SymbolicModel:
    """The Case 2 model; ``name``, ``description`` and ``restoring_force`` (a replacement of
    eq. 6, see :func:`tyre_loads`) make a variant, e.g. ``examples/my_gear.py``."""
    p = param_symbols(PARAMS)
    psi, delta = dynamicsymbols("psi delta")
    lam = sp.Symbol("lambda", real=True)
    coords = [psi, delta]
    e_eff = gear.effective_caster(p["e"], p["R"], p["phi"])
    kin = gear.gear_kinematics(psi, delta, p["phi"], p["lg0"], e_eff, p["h"])
    psi_dot = sp.diff(psi, dynamicsymbols._t)
    force, moment = tyre_loads(kin, lam, psi_dot, p, p["Fz"], restoring_force)
    Q = gear.generalized_forces(kin, coords, force, moment)
    lam_rate = tyre_rate(kin, lam, p)
    (Q_psi, Q_delta, lam_rate), pairs = gear.to_plain([*Q, lam_rate], coords, NAMES)
    (q_psi, u_psi), (q_del, u_del) = pairs
    T = (p["Iz"] * u_psi**2 + p["Ix"] * u_del**2) / 2
    Vpot = (p["k_psi"] * q_psi**2 + p["k_delta"] * q_del**2) / 2
    Dis = (p["c_psi"] * u_psi**2 + p["c_delta"] * u_del**2) / 2
    states, mass, forcing = assemble_lagrange(
        pairs, T, Vpot, Dis, [Q_psi, Q_delta], first_order=[(lam, lam_rate)]
    )
    return SymbolicModel(
        name=name,
        description=description or "5th-order nonlinear NLG (seed Case 2): torsion, lateral, "
                                   "stretched-string tyre",
        family="nlg",
        states=states,
        state_info=STATE_INFO,
        params=tuple(p[n] for n in PARAMS),
        mass=mass,
        forcing=forcing,
        outputs={"e_eff": e_eff, "lg": p["lg0"] + 0 * q_psi,
                 "delta_star": p["lg0"] * q_del},
        output_units={"e_eff": "m", "lg": "m", "delta_star": "m"},
        output_descriptions={"e_eff": "effective (ground) caster length",
                             "lg": "gear length (constant in the 5th-order model)",
                             "delta_star": "lateral displacement of the gear's lower end, lg delta"},
        notes="Straight rolling (x = 0) is an equilibrium for every V, Fz.",
    )
