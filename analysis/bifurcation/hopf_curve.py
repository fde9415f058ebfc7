"""Two-parameter Hopf curves by pseudo-arclength continuation of the extended Hopf system.

The unknowns are u = (x, q_r, q_i, omega, locate, along) (:class:`~.hopf.HopfSystem` with
two free parameters), continued by :func:`~.continuation.continue_branch` inside the box
``along_range`` x ``locate_range``. Along the curve three test functions are monitored and
their zeros located (secant on the arclength, every trial corrected onto the curve):

* ``l1``: the first Lyapunov coefficient; a zero is a **generalized Hopf** (Bautin, GH)
  point, where the onset turns from soft to hard and a fold of cycles is born;
* ``double_hopf``: the product of Re(lambda) over the *other* complex pairs (one per pair);
  a zero is a **double-Hopf** point, where a second pair is on the imaginary axis (the
  torsion/lateral interaction);
* ``zero_hopf``: det(J) / omega^2, the product of the other eigenvalues; a zero is a
  zero-Hopf (fold-Hopf) point.

The normalization vector c of the eigenvector is the start eigenvector; when the
eigenvector has turned so far that |q| > ``RENORMALIZE`` (c^H q = 1 keeps it finite only
while q has a component along c), the branch is restarted from its last point with a new
c, so a curve is a chain of segments, reported as one. A curve also ends (status
``"stopped"``, with the reason) where omega -> 0 (a Bogdanov-Takens point) or where the
equilibrium leaves the model's domain (an output ``*_margin`` <= 0, e.g. the gas spring
fully compressed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..linear.boundary import parameter_index
from ..linear.equilibrium import EquilibriumError, check_domain
from .continuation import FAILED, Branch, ContinuationSettings, Event, continue_branch, locate_event
from .hopf import (
    DEGENERATE,
    HopfError,
    HopfPoint,
    HopfSystem,
    classify,
    make_hopf_point,
)

#: restart a segment when |q| exceeds this (normalization c^H q = 1 degrading)
RENORMALIZE = 4.0
#: a curve ends (status "stopped") where omega falls below this fraction of its start value
OMEGA_MIN = 1e-6
#: names of the special points by monitor
SPECIAL = {"l1": "generalized Hopf", "double_hopf": "double Hopf", "zero_hopf": "zero-Hopf"}


@dataclass
class SpecialPoint:
    """A codimension-2 point on a Hopf curve (SI)."""

    kind: str  # "generalized Hopf", "double Hopf" or "zero-Hopf"
    along: float
    locate: float
    omega: float
    converged: bool
    note: str = ""
    other_omega: float = float("nan")  # double Hopf: the second pair's frequency [rad/s]

    def row(self, along: str, locate: str) -> dict:
        return {"kind": self.kind, along: self.along, locate: self.locate,
                "frequency_Hz": self.omega / (2 * np.pi),
                "other_frequency_Hz": self.other_omega / (2 * np.pi), "converged": self.converged,
                "note": self.note}


@dataclass
class HopfCurve:
    """One continued Hopf curve: arrays per point, the end statuses and its special points."""

    along: str
    locate: str
    along_values: np.ndarray
    locate_values: np.ndarray
    omega: np.ndarray  # rad/s
    l1: np.ndarray
    criticality: list[str]
    mode: list[str]
    x: np.ndarray  # [m, n] equilibria
    status: tuple[str, str]  # end statuses (backward, forward)
    messages: tuple[str, str] = ("", "")
    special: list[SpecialPoint] = field(default_factory=list)
    steps: int = 0

    def __len__(self) -> int:
        return len(self.along_values)

    @property
    def failed(self) -> bool:
        return any(s in FAILED for s in self.status)

    def rows(self) -> list[dict]:
        return [{self.along: a, self.locate: b, "frequency_Hz": w / (2 * np.pi), "l1": l1,
                 "criticality": c, "mode": m}
                for a, b, w, l1, c, m in zip(self.along_values, self.locate_values, self.omega,
                                            self.l1, self.criticality, self.mode, strict=True)]


def _monitors(model, system: HopfSystem):
    n = system.n
    memo: dict[bytes, np.ndarray] = {}

    def l1(u):
        return system.lyapunov(u).l1

    def others(u):
        key = u.tobytes()
        if key not in memo:
            x, qr, qi, om, p = system.split(u)
            lam = np.linalg.eigvals(model.jac_x(x, p))
            k = np.argmin(np.abs(lam - 1j * abs(om)))
            kc = np.argmin(np.abs(lam + 1j * abs(om)))
            keep = np.ones(n, bool)
            keep[[k, kc]] = False
            memo.clear()  # only the latest point is asked for twice
            memo[key] = lam[keep]
        return memo[key]

    def double_hopf(u):
        lam = others(u)
        return float(np.prod(lam[lam.imag > 0].real))

    def zero_hopf(u):
        return float(np.prod(others(u)).real)

    return {"l1": l1, "double_hopf": double_hopf, "zero_hopf": zero_hopf}, others


def _segment_chain(model, p, along: str, locate: str, u0: np.ndarray, c: np.ndarray,
                   direction: np.ndarray, settings: ContinuationSettings, scale: np.ndarray, lower,
                   upper, progress, max_segments: int = 20) -> tuple[list[np.ndarray],
                                                                     list[HopfSystem], list[Branch]]:
    """Continue from u0 along ``direction`` [units of u], restarting when q degrades."""
    n = model.n_states
    pieces, systems, branches = [], [], []
    omega0 = abs(float(u0[3 * n]))
    lower = np.array(lower, dtype=float)
    lower[3 * n] = OMEGA_MIN * omega0  # omega -> 0 ends the curve (a Bogdanov-Takens point)
    steps_left = settings.max_steps
    for _ in range(max_segments):
        system = HopfSystem(model, p, [locate, along], c)
        system.set_row_scale(u0)

        def degraded(u, n=n, system=system):
            x, qr, qi, om, pu = system.split(u)
            try:
                check_domain(model, x, pu)
            except EquilibriumError as exc:
                return str(exc)
            return "renormalize" if np.linalg.norm(qr + 1j * qi) > RENORMALIZE else None

        mons, _ = _monitors(model, system)
        seg_settings = ContinuationSettings(**{**settings.__dict__, "max_steps": steps_left})
        br = continue_branch(system.residual, system.jacobian, u0, direction, seg_settings, scale,
                             lower, upper, mons, degraded, progress)
        pieces.append(br.points)
        systems.append(system)
        branches.append(br)
        steps_left -= len(br) - 1
        if br.status != "stopped" or br.message != "renormalize" or steps_left <= 0:
            break
        u0 = br.points[-1].copy()
        q = u0[n:2 * n] + 1j * u0[2 * n:3 * n]
        c = q / np.linalg.norm(q)
        u0[n:2 * n], u0[2 * n:3 * n] = (q / np.vdot(c, q)).real, (q / np.vdot(c, q)).imag
        direction = br.tangents[-1] * br.scale
    last = branches[-1]
    if last.status == "bounds" and f"(component {3 * n} " in last.message:
        last.status = "stopped"
        last.message = (f"the frequency fell to {last.points[-1, 3 * n]:.3g} rad/s: the Hopf "
                        f"curve ends at a Bogdanov-Takens point")
    return pieces, systems, branches


def hopf_curve(model, start: HopfPoint, along: str = "V", locate: str = "Fz",
               along_range: tuple[float, float] | None = None,
               locate_range: tuple[float, float] | None = None,
               settings: ContinuationSettings | None = None, progress: bool | str = False,
               locate_special: bool = True) -> HopfCurve:
    """Continue the Hopf curve through ``start`` in (along, locate), both ways, inside the box.

    Default box: along in [start/4, 4 start], locate in [0, 4 start] (SI). The arclength is
    scaled by the box sizes; ``settings`` defaults to steps of at most 2 % of the box.
    """
    if along == locate:
        raise HopfError(f"along and locate must differ (both {along!r})")
    ia, il = parameter_index(model, along, "along"), parameter_index(model, locate, "locate")
    p = start.p.copy()
    a0, b0 = float(p[ia]), float(p[il])
    along_range = along_range or (a0 / 4, 4 * a0)
    locate_range = locate_range or (0.0, 4 * abs(b0))
    n = model.n_states
    c = start.q / np.linalg.norm(start.q)
    q = start.q / np.vdot(c, start.q)
    u0 = np.r_[start.x, q.real, q.imag, start.omega, b0, a0]
    scale = np.r_[np.maximum(np.abs(start.x), 1.0), np.ones(2 * n), max(start.omega, 1.0),
                  max(np.ptp(locate_range), 1e-12), max(np.ptp(along_range), 1e-12)]
    settings = settings or ContinuationSettings(h0=0.005, h_min=1e-7, h_max=0.02, max_steps=400,
                                                tol=1e-11)
    lower = np.r_[np.full(3 * n + 1, -np.inf), locate_range[0], along_range[0]]
    upper = np.r_[np.full(3 * n + 1, np.inf), locate_range[1], along_range[1]]
    down = np.zeros(u0.size)
    down[-1] = -1.0  # first towards decreasing along, then exactly the opposite way
    _, back_sys, back_br = parts = _segment_chain(model, p, along, locate, u0, c, down, settings,
                                                  scale, lower, upper,
                                                  "Hopf curve (1/2)" if progress else False)
    back = _chain(*parts[:2])
    if back_br[-1].status == "closed":  # a closed curve: one way round is all of it
        fwd_sys, fwd_br, fwd = [], [back_br[-1]], back[:1]
    else:
        up = -back_br[0].tangents[0] * back_br[0].scale
        _, fwd_sys, fwd_br = parts = _segment_chain(model, p, along, locate, u0, c, up, settings,
                                                    scale, lower, upper,
                                                    "Hopf curve (2/2)" if progress else False)
        fwd = _chain(*parts[:2])
    chain = back[::-1] + fwd[1:]  # the start point once
    U = np.array([u for u, _ in chain])
    owners = [s for _, s in chain]
    hp = [make_hopf_point(model, s, u, locate) for u, s in zip(U, owners, strict=True)]
    curve = HopfCurve(
        along, locate, np.array([h.value(along) for h in hp]), np.array([h.value(locate) for h in hp]),
        np.array([h.omega for h in hp]), np.array([h.l1 for h in hp]), [h.criticality for h in hp],
        [h.mode for h in hp], np.array([h.x for h in hp]),
        (back_br[-1].status, fwd_br[-1].status), (back_br[-1].message, fwd_br[-1].message),
        steps=sum(len(b) - 1 for b in back_br + fwd_br[:len(fwd_sys)]))
    if locate_special:
        for br, sys in zip(back_br + fwd_br[:len(fwd_sys)], back_sys + fwd_sys, strict=True):
            curve.special += _special_points(model, sys, br, along, locate)
        curve.special.sort(key=lambda s: s.along)
    return curve


def _chain(pieces: list[np.ndarray], systems: list[HopfSystem]) -> list[tuple[np.ndarray, HopfSystem]]:
    """Points of consecutive segments with their systems, each restart point once."""
    out = []
    for i, (pts, sys) in enumerate(zip(pieces, systems, strict=True)):
        out += [(u, sys) for u in (pts if i == 0 else pts[1:])]
    return out


def _special_points(model, system: HopfSystem, br: Branch, along: str, locate: str) -> list[SpecialPoint]:
    mons, others = _monitors(model, system)
    out = []
    for ev in br.events:
        if ev.name == "l1" and _degenerate_pair(br, ev, model, system):
            continue  # l1 identically ~0 (a linear model): no GH point
        res = locate_event(system.residual, system.jacobian, br, ev, mons[ev.name])
        x, qr, qi, om, p = system.split(res.u)
        sp = SpecialPoint(SPECIAL[ev.name], float(p[parameter_index(model, along, "along")]),
                          float(p[parameter_index(model, locate, "locate")]), abs(float(om)), res.converged,
                          res.message)
        if ev.name == "double_hopf":
            lam = others(res.u)
            lam = lam[lam.imag > 0]
            if lam.size:
                sp.other_omega = float(lam[np.argmin(np.abs(lam.real))].imag)
        out.append(sp)
    return out


def _degenerate_pair(br: Branch, ev: Event, model, system: HopfSystem) -> bool:
    """True if l1 is zero to round-off at both ends of an l1 sign change."""
    for u in br.points[ev.index:ev.index + 2]:
        ly = system.lyapunov(u)
        if classify(ly.l1, ly.terms_scale) != DEGENERATE:
            return False
    return True

