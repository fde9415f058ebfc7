"""Seed Figure 5: normalized Coulomb torque over one shimmy cycle for several sigma.

sigma = eta_dot / (r_p omega Psi) (eq. 19). Two sources for the curves, both numeric
(no sympy here):

* ``"model"`` (default): the compiled ``coulomb9`` model's own ``T_CLM`` output at states
  with psi_dot = omega Psi cos(omega t) and eta_dot = sigma r_p omega Psi, divided by
  T_CLM_max = r_p (mu N + F_s) with N the model's ``N_bearing`` output at that state;
  the regularization v_eps of the parameter set is kept (visible only near sigma = 0);
* ``"eq19"``: the closed form -cos / sqrt(cos^2 + sigma^2).

``tests/test_friction.py`` checks that the two agree (and agree with the sympy
expression) when v_eps -> 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: the sigma values drawn by default (the paper's figure shows a family from 0 upward)
#: file name of Fig. 5 in an output folder (``friction-figure`` and ``reproduce``)
FIG5_FILE = "fig05_coulomb_torque.png"
DEFAULT_SIGMAS: tuple[float, ...] = (0.0, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0)


def normalized_torque_eq19(omega_t: np.ndarray, sigma: float) -> np.ndarray:
    """T_CLM / T_CLM_max of eq. (19) [-]; sigma = 0 gives the square wave -sign(cos)."""
    c = np.cos(np.asarray(omega_t, dtype=float))
    if sigma == 0:
        return -np.sign(c)
    return -c / np.sqrt(c * c + sigma * sigma)


def normalized_torque_model(model, omega_t: np.ndarray, sigma: float,
                            p: Sequence[float] | None = None, omega: float = 2 * np.pi * 8.0,
                            Psi: float = 0.02) -> np.ndarray:
    """T_CLM / (r_p (mu N + F_s)) from a compiled coulomb9-like model [-].

    The state is the model's equilibrium guess with psi = Psi sin(omega t),
    psi_dot = omega Psi cos(omega t) and eta_dot = sigma r_p omega Psi (eqs. 17-19);
    omega [rad/s] and Psi [rad] only set the scale against v_eps.
    """
    p = np.asarray(model.param_vector() if p is None else p, dtype=float)
    names = model.param_names
    r_p, mu, F_s = (p[names.index(k)] for k in ("r_p", "mu", "F_s"))
    i_psi, i_rate, i_eta_dot = (model.state_index(k) for k in ("psi", "psi_dot", "eta_dot"))
    i_T, i_N = model.output_names.index("T_CLM"), model.output_names.index("N_bearing")
    x0 = model.equilibrium_guess(p)
    out = np.empty(len(np.atleast_1d(omega_t)))
    for k, th in enumerate(np.atleast_1d(omega_t)):
        x = x0.copy()
        x[i_psi] = Psi * np.sin(th)
        x[i_rate] = omega * Psi * np.cos(th)
        x[i_eta_dot] = sigma * r_p * omega * Psi
        y = model.outputs(x, p)
        out[k] = y[i_T] / (r_p * (mu * y[i_N] + F_s))
    return out


def figure5_curves(sigmas: Sequence[float] = DEFAULT_SIGMAS, n: int = 721,
                   source: str = "model", model=None, p=None):
    """(omega_t [rad], {sigma: normalized torque}) over one cycle."""
    omega_t = np.linspace(0.0, 2 * np.pi, n)
    if source == "eq19":
        return omega_t, {s: normalized_torque_eq19(omega_t, s) for s in sigmas}
    if source != "model":
        raise ValueError(f"source must be 'model' or 'eq19', got {source!r}")
    if model is None:
        import nlgshimmy

        model = nlgshimmy.load("coulomb9")
    return omega_t, {s: normalized_torque_model(model, omega_t, s, p) for s in sigmas}


def plot_figure5(out_path: str | Path, sigmas: Sequence[float] = DEFAULT_SIGMAS,
                 source: str = "model", model=None, p=None) -> Path:
    """Write the Figure 5 PNG to ``out_path`` and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    omega_t, curves = figure5_curves(sigmas, source=source, model=model, p=p)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for s, y in curves.items():
        ax.plot(omega_t / (2 * np.pi), y, label=f"sigma = {s:g}")
    what = "coulomb9 T_CLM output" if source == "model" else "eq. (19)"
    ax.set_xlabel("t / T (one shimmy cycle, psi = Psi sin(omega t))")
    ax.set_ylabel("T_CLM / T_CLM,max")
    ax.set_title(f"Coulomb torque vs sigma = eta_dot / (r_p omega Psi) [{what}]", fontsize=9)
    ax.set_ylim(-1.1, 1.1)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
