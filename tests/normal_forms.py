"""Hopf and Bautin normal forms as SymbolicModels, for closed-form checks of bifurcation code.

All are planar, x = (x, y) with r^2 = x^2 + y^2, in family ``normal_form`` (registered on
import) with the parameters

* ``mu`` [1/s]: distance from the Hopf point (the eigenvalues are mu +- i omega);
* ``omega`` [rad/s]: the Hopf frequency;
* ``c3``, ``b3``: real and imaginary part of the cubic coefficient, dz/dt = (mu + i omega) z
  + (c3 + i b3) |z|^2 z in the complex coordinate z = x + i y;
* ``c5``: the quintic coefficient (Bautin), + c5 |z|^4 z;
* ``a20, a11, a02, b20, b11, b02``: quadratic terms of the ``quadratic_hopf`` model.

Closed forms (Kuznetsov's normalization <q, q> = 1, which gives x - x* ~ 2 Re(z q)):
l1 = 2 c3 / omega at mu = 0 for ``stuart_landau`` and ``bautin``; the cycle of
``stuart_landau`` has radius r = sqrt(-mu / c3) and angular frequency omega + b3 r^2;
``bautin`` has its GH point at c3 = 0, mu = 0 and its fold of cycles on c3^2 = 4 c5 mu
(r^2 = -c3 / (2 c5) there). ``ring_hopf`` has the closed Hopf curve mu^2 + b3^2 = 1.
For ``quadratic_hopf`` at mu = 0 (Guckenheimer & Holmes,
eq. 3.4.11) r' = a r^3 with

    a = (f_xxx + f_xyy + g_xxy + g_yyy) / 16
        + (f_xy (f_xx + f_yy) - g_xy (g_xx + g_yy) - f_xx g_xx + f_yy g_yy) / (16 omega)

and l1 = 2 a / omega.
"""

from __future__ import annotations

from pathlib import Path

import sympy as sp

from nlgshimmy.model.parameters import ParameterSpec, register_family
from nlgshimmy.model.symbolic import StateInfo, SymbolicModel, param_symbols

FAMILY = "normal_form"
PARAMS_TOML = Path(__file__).with_name("normal_forms.toml")

_FREE = dict(lo=-1e6, hi=1e6)
register_family(FAMILY, [
    ParameterSpec("mu", "distance from the Hopf point (real part of the eigenvalues)", "1/s", **_FREE),
    ParameterSpec("omega", "Hopf frequency", "rad/s", 0.0, 1e6, lo_open=True),
    ParameterSpec("c3", "real part of the cubic coefficient", "1/s", **_FREE),
    ParameterSpec("b3", "imaginary part of the cubic coefficient", "1/s", **_FREE),
    ParameterSpec("c5", "quintic coefficient (Bautin)", "1/s", **_FREE),
    *(ParameterSpec(n, "quadratic coefficient", "1/s", **_FREE)
      for n in ("a20", "a11", "a02", "b20", "b11", "b02")),
    *(ParameterSpec(f"r{n}", f"Roessler's {n}", "-", **_FREE) for n in "abc"),
])

STATES = (StateInfo("x", "-", "real part of z"), StateInfo("y", "-", "imaginary part of z"))


def _model(name: str, names: tuple[str, ...], rhs) -> SymbolicModel:
    p = param_symbols(names)
    x, y = sp.symbols("x y", real=True)
    return SymbolicModel(name=name, description=f"{name} normal form", family=FAMILY,
                         states=(x, y), state_info=STATES, params=tuple(p[n] for n in names),
                         mass=sp.eye(2), forcing=sp.Matrix(rhs(x, y, p)),
                         default_parameter_set=str(PARAMS_TOML))


def stuart_landau() -> SymbolicModel:
    """dz/dt = (mu + i omega) z + (c3 + i b3) |z|^2 z: supercritical for c3 < 0."""
    def rhs(x, y, p):
        r2 = x**2 + y**2
        re, im = p["mu"] + p["c3"] * r2, p["omega"] + p["b3"] * r2
        return [re * x - im * y, im * x + re * y]

    return _model("stuart_landau", ("mu", "omega", "c3", "b3"), rhs)


def bautin() -> SymbolicModel:
    """dz/dt = (mu + i omega) z + c3 |z|^2 z + c5 |z|^4 z: generalized Hopf at mu = c3 = 0."""
    def rhs(x, y, p):
        r2 = x**2 + y**2
        re = p["mu"] + p["c3"] * r2 + p["c5"] * r2**2
        return [re * x - p["omega"] * y, p["omega"] * x + re * y]

    return _model("bautin", ("mu", "omega", "c3", "c5"), rhs)


def ring_hopf() -> SymbolicModel:
    """dz/dt = (mu^2 + b3^2 - 1 + i omega) z + c3 |z|^2 z: the Hopf curve is the unit circle
    of (mu, b3), a closed curve."""
    def rhs(x, y, p):
        r2 = x**2 + y**2
        re = p["mu"] ** 2 + p["b3"] ** 2 - 1 + p["c3"] * r2
        return [re * x - p["omega"] * y, p["omega"] * x + re * y]

    return _model("ring_hopf", ("mu", "omega", "c3", "b3"), rhs)


def quadratic_hopf() -> SymbolicModel:
    """Stuart-Landau (b3 = 0) plus general quadratic terms: B enters l1."""
    names = ("mu", "omega", "c3", "a20", "a11", "a02", "b20", "b11", "b02")

    def rhs(x, y, p):
        r2 = x**2 + y**2
        fx = p["a20"] * x**2 + p["a11"] * x * y + p["a02"] * y**2
        gy = p["b20"] * x**2 + p["b11"] * x * y + p["b02"] * y**2
        re = p["mu"] + p["c3"] * r2
        return [re * x - p["omega"] * y + fx, p["omega"] * x + re * y + gy]

    return _model("quadratic_hopf", names, rhs)


def quadratic_hopf_a(omega: float, c3: float, a20: float, a11: float, a02: float, b20: float,
                     b11: float, b02: float) -> float:
    """Guckenheimer-Holmes cubic coefficient a of ``quadratic_hopf`` at mu = 0 [1/s]."""
    fxx, fxy, fyy = 2 * a20, a11, 2 * a02
    gxx, gxy, gyy = 2 * b20, b11, 2 * b02
    cubic = (6 * c3 + 2 * c3 + 2 * c3 + 6 * c3) / 16  # f_xxx + f_xyy + g_xxy + g_yyy of c3 r^2 x, y
    return cubic + (fxy * (fxx + fyy) - gxy * (gxx + gyy) - fxx * gxx + fyy * gyy) / (16 * omega)


def roessler() -> SymbolicModel:
    """Roessler's system X' = -Y - Z, Y' = X + a Y, Z' = b + Z (X - c) in states a tenth of
    X, Y, Z (x = X / 10 is named psi, the state the cycle tools size a cycle by; its cycles
    stay inside the default |psi| <= 1 rad limit): for a = b = 0.2 the period-1 cycle
    doubles its period near c = 2.83, the first of the cascade to chaos."""
    p = param_symbols(("ra", "rb", "rc"))
    x, y, z = sp.symbols("psi y z", real=True)
    info = tuple(StateInfo(n, "-", n) for n in ("psi", "y", "z"))
    rhs = [-y - z, x + p["ra"] * y, p["rb"] / 10 + z * (10 * x - p["rc"])]
    return SymbolicModel(name="roessler", description="Roessler system", family=FAMILY,
                         states=(x, y, z), state_info=info, params=tuple(p.values()),
                         mass=sp.eye(3), forcing=sp.Matrix(rhs), default_parameter_set=str(PARAMS_TOML))


BUILDERS = {"stuart_landau": stuart_landau, "bautin": bautin, "quadratic_hopf": quadratic_hopf,
            "ring_hopf": ring_hopf, "roessler": roessler}
