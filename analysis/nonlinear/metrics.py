"""Steady-state response metrics and shimmy classification (the paper leaves these open).

Definitions (``docs/simulation.md``), all over the final window of a run (default the last
5 s of 30 s):

* amplitude of a signal = half its peak-to-peak value in the window (rad or m), over the
  samples and the run's extrema refined on the dense output (``SimulationResult.extrema``,
  generated integrator); from samples alone at f_s it is low by up to 1 - cos(pi f / f_s)
  (5e-4 for 10 Hz at 1 kHz);
* strokes: ``delta* = delta l_g`` and ``beta* = beta l_g`` with the gear length l_g(t) of the
  model (its ``lg`` output, else the ``lg0`` parameter) [m]; axial stroke = amplitude of eta [m];
* dominant frequency [Hz] of the larger DoF (psi or delta, in rad) from its mean crossings,
  linearly interpolated (NaN when it does not oscillate);
* growth rate [1/s] of that DoF: slope of ln(half swing between consecutive extrema) against
  time over the window (refined extrema when the run has them, else the samples' extrema)
  (negative: still decaying, ~0: limit cycle, positive: still growing);
  NaN below ``noise_factor`` times the run's absolute tolerance (a fully decayed response
  at the integrator's atol has a growth rate of random sign);
* mean stroke rate ``eta_rate`` [m/s]: least-squares slope of eta over the window; the
  stroke has plateaued (the window lies after the compression of a step start) when
  ``|eta_rate| <= STROKE_RATE_TOL`` (:func:`stroke_settled`);
* class (:func:`classify`, in this order): runs that did not end "ok" are ``diverged``
  (status diverged or state-limit) or ``failed``; ``stable`` if psi and delta amplitudes are
  both below ``stable_amplitude`` and the response is not growing; ``growing`` if the envelope
  still grows at the end of the window (growth rate > ``growth_tol``), whatever its
  amplitude: the response has not reached its attractor within t_end (an onset: a small
  response leaving an unstable equilibrium, or a cycle still building up), which must be
  called neither stable nor a shimmy class; ``decaying`` if the envelope is clearly decaying
  at t_end (growth rate < -``growth_tol``) and psi and delta never exceeded
  ``DECAY_PEAK_FACTOR`` x the start's angle: the initial disturbance dying out, not yet
  settled (no shimmy, ``NO_SHIMMY``); ``onset`` if the larger of psi_amp and delta_amp is
  below ``shimmy_amplitude`` (and the response neither grows nor clearly decays): a small
  response that has neither died out nor developed into shimmy; else the shimmy classes
  (``SHIMMY``): ``rotational-dominant`` if ``psi_amp >= dominance_ratio * delta_amp``, else
  ``lateral-dominant`` (both angles in rad, see ``docs/simulation.md`` for why). A response
  that first grew beyond its start and now decays is settling onto (or between) limit cycles
  and stays shimmy. Non-ok runs carry NaN metrics, never a fake amplitude.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

#: class labels; a map stores the index (new classes are appended, so stored codes keep their meaning)
CLASSES = ("stable", "rotational-dominant", "lateral-dominant", "diverged", "failed", "growing",
           "decaying", "onset")
#: classes without shimmy: the stable region of the region plots and of point A
NO_SHIMMY = ("stable", "decaying")
#: the shimmy classes: settled limit cycles (not growing, above shimmy_amplitude)
SHIMMY = ("rotational-dominant", "lateral-dominant")
#: responses that are neither no-shimmy nor settled shimmy: still growing, or small and not decaying
ONSET = ("growing", "onset")
#: a decaying response never rose above this factor x the start's angle (allowance for the first
#: swing)
DECAY_PEAK_FACTOR = 1.1
#: the outputs :func:`response_metrics` reads (a run kept only for its metrics need no others)
METRIC_OUTPUTS = ("lg",)
#: metric names in the order of :meth:`ResponseMetrics.values`
METRIC_NAMES = ("psi_amp", "delta_amp", "delta_star_amp", "beta_amp", "beta_star_amp",
                "eta_amp", "eta_mean", "frequency", "growth_rate", "eta_rate")
METRIC_UNITS = {"psi_amp": "rad", "delta_amp": "rad", "delta_star_amp": "m", "beta_amp": "rad",
                "beta_star_amp": "m", "eta_amp": "m", "eta_mean": "m", "frequency": "Hz",
                "growth_rate": "1/s", "eta_rate": "m/s"}
#: name -> (long_name, definition) of each metric, for file metadata (see the module docstring)
METRIC_DESCRIPTIONS = {
    "psi_amp": ("rotational (torsion) amplitude psi",
                "half the peak-to-peak value of psi over the final metrics window"),
    "delta_amp": ("lateral amplitude delta",
                  "half the peak-to-peak value of delta over the final metrics window"),
    "delta_star_amp": ("lateral stroke amplitude delta*",
                       "half the peak-to-peak value of delta* = delta * l_g (l_g: the model's lg output, "
                       "else lg0) over the final metrics window"),
    "beta_amp": ("longitudinal amplitude beta",
                 "half the peak-to-peak value of beta over the final metrics window (NaN: model "
                 "without beta)"),
    "beta_star_amp": ("longitudinal stroke amplitude beta*",
                      "half the peak-to-peak value of beta* = beta * l_g over the final metrics window "
                      "(NaN: model without beta)"),
    "eta_amp": ("axial stroke amplitude eta",
                "half the peak-to-peak value of the shock-absorber stroke eta over the final metrics "
                "window (NaN: model without eta)"),
    "eta_mean": ("mean axial stroke eta", "mean of eta over the final metrics window (NaN: model "
                 "without eta)"),
    "frequency": ("dominant frequency",
                  "from the mean crossings of the larger of psi and delta (in rad) over the final "
                  "metrics window, linearly interpolated; NaN when it does not oscillate"),
    "growth_rate": ("envelope growth rate",
                    "least-squares slope of ln(half swing between consecutive extrema) against time "
                    "over the final metrics window, for the larger of psi and delta: negative "
                    "decaying, ~0 limit cycle, positive growing; NaN below noise_factor x abstol"),
    "eta_rate": ("mean stroke rate",
                 "least-squares slope of eta over the final metrics window; |eta_rate| <= "
                 "STROKE_RATE_TOL means the stroke has plateaued (NaN: model without eta)"),
}
#: the stroke has plateaued in the window when |eta_rate| <= this [m/s] (5 mm over a 5 s window)
STROKE_RATE_TOL = 1e-3


@dataclass(frozen=True)
class MetricOptions:
    """Classification thresholds: stable_amplitude [rad] (psi and delta both below: stable,
    unless growing); shimmy_amplitude [rad] (a response whose larger amplitude is below it and
    that neither grows nor decays is ``onset``, not shimmy; >= stable_amplitude);
    dominance_ratio [-] (psi_amp >= ratio * delta_amp: rotational-dominant); growth_tol [1/s]
    (a response growing faster is ``growing``, not stable nor shimmy; one decaying faster than
    -growth_tol is ``decaying``, not shimmy; 0.01 1/s is 5 % over a 5 s window); noise_factor
    [-] (amplitudes below noise_factor x the run's abstol carry no growth rate: it would be
    integration noise)."""

    stable_amplitude: float = 1e-3
    dominance_ratio: float = 1.0
    growth_tol: float = 0.01
    noise_factor: float = 100.0
    shimmy_amplitude: float = 5e-3

    def __post_init__(self) -> None:
        if not (0 < self.stable_amplitude < 1):
            raise ValueError(f"stable_amplitude = {self.stable_amplitude!r} rad is outside (0, 1)")
        if not (self.stable_amplitude <= self.shimmy_amplitude < 1):
            raise ValueError(f"shimmy_amplitude = {self.shimmy_amplitude!r} rad is outside "
                             f"[stable_amplitude={self.stable_amplitude:g}, 1)")
        if not (0 < self.dominance_ratio < math.inf):
            raise ValueError(f"dominance_ratio = {self.dominance_ratio!r} is outside (0, inf)")
        if not (0 <= self.growth_tol < math.inf):
            raise ValueError(f"growth_tol = {self.growth_tol!r} 1/s is outside [0, inf)")
        if not (0 <= self.noise_factor < math.inf):
            raise ValueError(f"noise_factor = {self.noise_factor!r} is outside [0, inf)")

    def to_attrs(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ResponseMetrics:
    """Metrics of one run (SI units, see module docstring); absent DoFs are NaN."""

    psi_amp: float
    delta_amp: float
    delta_star_amp: float
    beta_amp: float
    beta_star_amp: float
    eta_amp: float
    eta_mean: float
    frequency: float
    growth_rate: float
    eta_rate: float
    classification: str
    status: str

    def values(self) -> list[float]:
        return [getattr(self, n) for n in METRIC_NAMES]


def half_peak_to_peak(signal: np.ndarray, *more: np.ndarray) -> float:
    """Half the peak-to-peak value of ``signal`` (its amplitude, same unit), over ``more``
    values too (e.g. refined extrema: the same as of their concatenation, without the copy)."""
    parts = [a for a in (np.asarray(x, dtype=float) for x in (signal, *more)) if a.size]
    if not parts:
        raise ValueError("amplitude of an empty signal")
    hi, lo = [float(a.max()) for a in parts], [float(a.min()) for a in parts]
    if any(map(math.isnan, hi)):  # as np.max of their concatenation: NaN wins
        return math.nan
    return 0.5 * (max(hi) - min(lo))


def crossing_frequency(t: np.ndarray, signal: np.ndarray) -> float:
    """Frequency [Hz] from the upward mean crossings of ``signal`` (NaN if fewer than 2)."""
    s = np.asarray(signal, dtype=float) - np.mean(signal)
    up = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    if up.size < 2:
        return math.nan
    tc = t[up] - s[up] * (t[up + 1] - t[up]) / (s[up + 1] - s[up])
    return float((up.size - 1) / (tc[-1] - tc[0]))


def growth_rate(t: np.ndarray, signal: np.ndarray) -> float:
    """Exponential growth rate [1/s] of the oscillation envelope of a sampled signal (its
    extrema between samples, then :func:`envelope_growth_rate`)."""
    s = np.asarray(signal, dtype=float)
    d = np.diff(s)
    ext = np.nonzero(d[:-1] * d[1:] < 0)[0] + 1
    return envelope_growth_rate(np.asarray(t)[ext], s[ext])


def envelope_growth_rate(t_ext: np.ndarray, x_ext: np.ndarray) -> float:
    """Growth rate [1/s] from successive extrema (t_ext [s], x_ext): least-squares slope of
    ln(half swing) against time, half swings between consecutive extrema (offset-free; NaN
    with fewer than 3 swings)."""
    t_ext, s = np.asarray(t_ext, dtype=float), np.asarray(x_ext, dtype=float)
    if s.size < 4:
        return math.nan
    swing = 0.5 * np.abs(np.diff(s))
    ok = swing > 0
    if np.count_nonzero(ok) < 3:
        return math.nan
    t_mid = 0.5 * (t_ext[1:] + t_ext[:-1])
    return least_squares_slope(t_mid[ok], np.log(swing[ok]))


def least_squares_slope(t: np.ndarray, y: np.ndarray) -> float:
    """Slope of the least-squares line through (t, y) (y's unit per t's), from centred sums:
    np.polyfit's value to rounding, without its SVD (a map called it twice a run: ~0.4 ms)."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    tc = t - t.mean()
    return float(np.dot(tc, y - y.mean()) / np.dot(tc, tc))


def classify(psi_amp: float, delta_amp: float, status: str = "ok",
             options: MetricOptions | None = None, growth: float = math.nan,
             grew: bool = False) -> str:
    """Class label (one of ``CLASSES``, rules in the module docstring) from amplitudes [rad],
    a run status, the envelope growth rate [1/s] (NaN: unknown, treated as neither growing
    nor decaying) and ``grew``: the response rose above ``DECAY_PEAK_FACTOR`` x its start
    during the run (then a decaying envelope is a shimmy settling, not ``decaying``). A NaN
    amplitude is a coordinate the model does not have (no delta in a torsion-only model such
    as somieski1997): it neither breaks stability nor dominates."""
    o = options or MetricOptions()
    if status != "ok":
        return "failed" if status == "failed" else "diverged"
    largest = max((a for a in (psi_amp, delta_amp) if not math.isnan(a)), default=0.0)
    if growth > o.growth_tol:
        return "growing"
    if largest < o.stable_amplitude:
        return "stable"
    if growth < -o.growth_tol and not grew:
        return "decaying"
    if largest < o.shimmy_amplitude:
        return "onset"
    return dominant_class(psi_amp, delta_amp, o.dominance_ratio)


def dominant_class(psi_amp: float, delta_amp: float, dominance_ratio: float = 1.0) -> str:
    """``rotational-dominant`` if ``psi_amp >= dominance_ratio * delta_amp`` (amplitudes in
    rad; a NaN delta is a model without the lateral DoF), else ``lateral-dominant``: the one
    rule that names a shimmy cycle's type, for time integrations and computed cycles alike."""
    if math.isnan(delta_amp) or psi_amp >= dominance_ratio * delta_amp:
        return "rotational-dominant"
    return "lateral-dominant"


def _nan_metrics(status: str, options: MetricOptions) -> ResponseMetrics:
    return ResponseMetrics(*([math.nan] * len(METRIC_NAMES)), classify(0, 0, status, options), status)


def response_metrics(result, options: MetricOptions | None = None) -> ResponseMetrics:
    """Metrics of a :class:`~nlgshimmy.analysis.nonlinear.history.SimulationResult` over its window."""
    o = options or MetricOptions()
    if result.status != "ok":
        return _nan_metrics(result.status, o)
    # the window as a slice (the samples' times increase): the same samples as
    # result.window_mask(), each taken once as a contiguous copy
    w = slice(int(np.searchsorted(result.t, result.window_start - 1e-12)), None)
    t = result.t[w]
    names = result.state_names

    extrema = getattr(result, "extrema", None) or {}
    t0 = result.window_start - 1e-12
    windows, refinements = {}, {}  # each state's window and refined extrema, taken once

    def win(name):
        if name not in windows:
            windows[name] = np.ascontiguousarray(result.x[names.index(name)][w]) if name in names else None
        return windows[name]

    def refined(name):
        """extrema (t, x) in the window refined on the dense output, or None"""
        if name not in refinements:
            refinements[name] = None
            if name in extrema:
                te, xe = (np.asarray(a, dtype=float) for a in extrema[name])
                keep = te >= t0
                refinements[name] = te[keep], xe[keep]
        return refinements[name]

    lg = _gear_length(result, w) if ("delta" in names or "beta" in names) else math.nan
    amps = {}
    for dof in ("psi", "delta", "beta", "eta"):
        ext = refined(dof) if dof in names else None  # the window's samples and refined extrema
        amps[dof] = (half_peak_to_peak(win(dof), *([] if ext is None else [ext[1]])) if dof in names
                     else math.nan)
    stroke = {d: _stroke_amplitude(result, w, win(d), lg, refined(d)) if d in names else math.nan
              for d in ("delta", "beta")}
    eta = win("eta")
    lead = "psi" if amps["psi"] >= amps["delta"] or math.isnan(amps["delta"]) else "delta"
    atol = result.options.abstol if result.options is not None else 0.0
    if amps[lead] <= o.noise_factor * atol:
        rate = math.nan
    elif refined(lead) is not None:
        rate = envelope_growth_rate(*refined(lead))
    else:
        rate = growth_rate(t, win(lead))
    cls = classify(amps["psi"], amps["delta"], "ok", o, rate, _grew(result))
    return ResponseMetrics(amps["psi"], amps["delta"], stroke["delta"], amps["beta"], stroke["beta"],
                           amps["eta"], float(np.mean(eta)) if eta is not None else math.nan,
                           crossing_frequency(t, win(lead)), rate,
                           least_squares_slope(t, eta) if eta is not None and t.size > 1 else math.nan,
                           cls, "ok")


def stroke_settled(metrics: ResponseMetrics, tol: float = STROKE_RATE_TOL) -> bool:
    """True unless the stroke still drifts in the window: |eta_rate| > ``tol`` [m/s] (the
    least-squares slope of eta over the window; models without a stroke count as settled)."""
    return not abs(metrics.eta_rate) > tol


def _grew(result) -> bool:
    """True if |psi| or |delta| rose above DECAY_PEAK_FACTOR x the start's larger angle
    (|psi0|, |delta0|) anywhere in the run (every stored sample, monitor record included);
    False when the start is unknown."""
    if result.options is None:
        return False
    rows = [result.x[result.state_names.index(d)] for d in ("psi", "delta") if d in result.state_names]
    peak = max(max(float(x.max()), -float(x.min())) for x in rows)  # max |x|, no temporary
    start = max(abs(result.options.psi0), abs(getattr(result.options, "delta0", 0.0)))
    return peak > DECAY_PEAK_FACTOR * start


def _stroke_amplitude(result, w: slice, s: np.ndarray, lg, ext) -> float:
    """Half peak-to-peak of s * l_g [m]; the refined extrema count with l_g interpolated at
    their times (l_g varies slowly, with the stroke)."""
    if ext is None or not ext[0].size:
        return half_peak_to_peak(s * lg)
    lg_e = np.interp(ext[0], result.t[w], lg) if np.ndim(lg) else lg
    return half_peak_to_peak(s * lg, ext[1] * lg_e)


def _gear_length(result, w: slice):
    """l_g(t) over the window [m]: the ``lg`` output, else the ``lg0`` parameter."""
    if "lg" in result.output_names:
        return np.ascontiguousarray(result.y[result.output_names.index("lg")][w])
    if result.p is not None and "lg0" in result.param_names:
        return result.p[result.param_names.index("lg0")]
    raise ValueError(f"model {result.model}: neither an 'lg' output nor an 'lg0' parameter for strokes")
