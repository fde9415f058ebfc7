"""``reproduce``: every figure of the seed paper this project can make, with an index page.

Figure 5 (Coulomb torque, ``friction_figure``), Figs 8-10 (linear charts, ``linear_charts``),
Fig 7 style (amplitude against V, Cases 2 and 3), Fig 11 (Case 2 amplitude surfaces), Figs
12-14 (region boundaries with the linear boundary; time histories at points A, B, C; Case 3
vs Case 4 over the first 4 s), Fig 15 (friction sub-cases 4a-4c). With extra ``starts``
every case map runs each point from the paper's start and from those
(:mod:`.nonlinear.attractors`): the figures keep the paper's single-start classes, add the
multistable points as a hatched region, show the responses of every attractor in the time
histories of a multistable point, and an attractor map per case (Cases 2, 3, 4) shows where
each start's attractor lies. Maps are saved under
``DIR/maps/<case>/map.nc`` (resumable: rerunning resumes). ``DIR/index.md`` lists each
figure, the command that makes it and its settings.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .nonlinear.attractors import Start
from .nonlinear.maps import ShimmyMap, common_points, plan_map, run_map
from .nonlinear.metrics import SHIMMY
from .nonlinear.simulate import SimulationOptions, simulate
from .stage_progress import StageProgress

#: the paper's cases: name -> (model, parameter set when the base is Table 1)
CASES = {
    "case2": ("nonlinear5", "seed-table1"),
    "case3": ("nonlinear9", "seed-table1"),
    "case4": ("coulomb9", "seed-table1"),
    "case4a": ("coulomb9", "seed-case4a"),
    "case4b": ("coulomb9", "seed-case4b"),
    "case4c": ("coulomb9", "seed-case4c"),
}
#: the friction sub-cases as changes of the base set (the paper: F_s = 0, mu / 2, r_p / 2);
#: with the Table 1 base they equal the built-in sets seed-case4a/b/c
SUBCASES = {
    "case4a": lambda b: {"F_s": 0.0},
    "case4b": lambda b: {"mu": b["mu"] / 2},
    "case4c": lambda b: {"r_p": b["r_p"] / 2},
}
DEFAULT_BASE = "seed-table1"
#: models every run of ``reproduce`` loads (built first, with messages, if stale)
MODELS = ("linear5", "nonlinear5", "nonlinear9", "coulomb9")
#: rough relative cost of one map point per model (nonlinear5 = 1, about 6 ms of wall time per
#: point with the generated run routine on 2 workers; from a quiet ``reproduce --quick`` on the
#: 2-core development machine); only the overall time estimate uses these numbers
POINT_COST = {"nonlinear5": 1.0, "nonlinear9": 2.0, "coulomb9": 3.0}
#: rough cost of starting a map's worker pool, in the same unit
MAP_COST = 80.0
#: rough cost of other work in the same unit: building a model's library (1.3 s, 1.9 s, 20 s,
#: 33 s), one time history (recorded in full, in this process), the linear charts (quick, full)
BUILD_COST = {"linear5": 200.0, "nonlinear5": 300.0, "nonlinear9": 3300.0, "coulomb9": 5500.0}
HISTORY_COST = 50.0
CHARTS_COST = (330.0, 3300.0)


def case_parameters(case: str, base=None):
    """ParameterSet of a case: ``base`` (default Table 1) with the sub-case's changes."""
    from ..model.parameters import load_parameter_set

    base = base if base is not None else load_parameter_set(DEFAULT_BASE)
    change = SUBCASES.get(case)
    return base.with_values(**change(base)) if change else base


@dataclass(frozen=True)
class ReproduceSettings:
    """Grids (a, b, n) for V [m/s] and Fz [N], the Fig 7 line (n velocities at fz_line [N])."""

    v_grid: tuple = (5.0, 100.0, 40)
    fz_grid: tuple = (1e4, 2e5, 39)
    n_line: int = 40
    fz_line: float = 1.5e5
    sim: SimulationOptions = field(default_factory=SimulationOptions)
    #: extra starts of the case maps (besides sim's psi0); () one start per point, the paper's
    starts: tuple[Start, ...] = ()

    @classmethod
    def quick(cls) -> ReproduceSettings:
        return cls(v_grid=(5.0, 100.0, 14), fz_grid=(1e4, 2e5, 12), n_line=16)

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        return np.linspace(*self.v_grid[:2], int(self.v_grid[2])), np.linspace(*self.fz_grid[:2],
                                                                               int(self.fz_grid[2]))


@dataclass
class IndexEntry:
    figure: str
    files: list[str]
    command: str
    settings: str


def _range(g) -> str:
    return f"{g[0]:g}:{g[1]:g}:{int(g[2])}"


class Reproducer:
    """Computes the maps once and draws every figure into ``out``."""

    def __init__(self, out: Path, settings: ReproduceSettings, workers: int, scheduler: str | None,
                 progress: bool, points: dict | None, base=None, base_ref: str = DEFAULT_BASE):
        self.out, self.s, self.workers, self.scheduler = out, settings, workers, scheduler
        self.progress, self.user_points = progress, points
        self.base, self.base_ref = base, base_ref  # None: Table 1 (the paper's cases)
        self.entries: list[IndexEntry] = []
        self._maps: dict[str, ShimmyMap] = {}
        self._models: dict = {}
        self.prog = None  # StageProgress of the whole run (None: no overall progress)

    def advance(self, n_points: int, model: str) -> None:
        """Count ``n_points`` finished map points of ``model`` in the overall progress."""
        if self.prog is not None:
            self.prog.advance(n_points * POINT_COST.get(model, 1.0))

    def model(self, name: str):
        import nlgshimmy

        if name not in self._models:
            self._models[name] = nlgshimmy.load(name)
        return self._models[name]

    def pset(self, case: str):
        return case_parameters(case, self.base)

    def params(self, case: str, **values):
        name, _ = CASES[case]
        return self.model(name).param_vector(self.pset(case), **values)

    def params_text(self, case: str) -> str:
        """The ``--params/--set`` options that give this case's parameter set."""
        if self.base is None:
            return f"--params {CASES[case][1]}"
        change = SUBCASES.get(case, lambda b: {})(self.base)
        sets = "".join(f" --set {k}={v:g}" for k, v in change.items())
        return f"--params {self.base_ref}{sets}"

    def map(self, case: str) -> ShimmyMap:
        if case not in self._maps:
            name, _ = CASES[case]
            V, F = self.s.axes()
            plan = plan_map(self.model(name), V, F, self.pset(case), sim=self.s.sim, starts=self.s.starts)
            self._maps[case] = run_map(plan, self.out / "maps" / case, workers=self.workers,
                                       scheduler=self.scheduler, progress=self.progress,
                                       desc=f"map {case_label(case)} ({name})",
                                       on_points=lambda n: self.advance(n, name))
        return self._maps[case]

    def start_text(self) -> str:
        """The ``--start`` option of the commands (empty for the default, the paper's start)."""
        return "" if self.s.sim.start == "paper" else f" --start {self.s.sim.start}"

    def starts_text(self) -> str:
        """The ``--starts`` option of the map commands (empty for one start per point)."""
        return f" --starts {' '.join(_starts_items(self.s.starts))}" if self.s.starts else ""

    def map_command(self, case: str) -> str:
        name, _ = CASES[case]
        return (f"nlgshimmy map --model {name} {self.params_text(case)} --v-range {_range(self.s.v_grid)} "
                f"--fz-range {_range(self.s.fz_grid)}{self.start_text()}{self.starts_text()} "
                f"--out DIR/maps/{case}")

    def add(self, figure: str, files: list[Path], command: str, settings: str) -> None:
        rel = [str(Path(f).resolve().relative_to(self.out.resolve())) for f in files]
        self.entries.append(IndexEntry(figure, rel, command, settings))

    def linear_boundary(self, V: np.ndarray, also: str | None = None):
        """label -> (V, Fz_crit): linear5 (Case 1) and optionally the linearization of model
        ``also`` at straight rolling; None if the boundary module is missing."""
        try:
            from .linear.boundary import stability_boundary
        except ImportError:
            return None
        out = {}
        for name, label in (("linear5", "linear model (Case 1, eq. 27)"),
                            (also, f"linearization of {also}")):
            if name:
                m = self.model(name)
                out[label] = (V, stability_boundary(m, V, p=m.param_vector(self.pset("case2"))).critical())
        return out

    def points(self, cases: list[str]) -> dict:
        """The one point set (A, B, C) of a figure drawing the maps of ``cases``: the user's
        ``--points``, else :func:`~.maps.common_points` over all of those maps (name ->
        (V [m/s], Fz [N]), or None where no settled interior point is common to all)."""
        return common_points([self.map(c) for c in cases], points=self.user_points)

    def points_text(self, points: dict, cases: list[str]) -> str:
        """How a figure's points were chosen and where they are (for index.md)."""
        where = ", ".join(f"{k} = ({v[0]:.4g} m/s, {v[1] / 1e3:.4g} kN)" for k, v in _valid(points).items())
        if self.user_points:
            return f"points {where or '(none)'} given by --points"
        missing = [k for k, v in points.items() if v is None]
        return (f"points {where or '(none)'}: for each region the settled grid point off the grid "
                f"edges deepest inside the region common to {', '.join(cases)}"
                + (f"; no point {', '.join(missing)} (none common to these maps)" if missing else ""))

    def histories(self, case: str, points: dict, record: str = "full") -> dict:
        from dataclasses import replace

        name, _ = CASES[case]
        sim = replace(self.s.sim, record=record)
        return {k: simulate(self.model(name), self.params(case, V=v, Fz=f), sim)
                for k, (v, f) in points.items()}

    def attractor_histories(self, case: str, points: dict) -> dict:
        """point -> {label: result}: the run from the paper's start and, where the case's
        multi-start map found more than one attractor, one run from the first start reaching
        each other attractor (full records), so both responses are drawn."""
        from dataclasses import replace

        main = self.histories(case, points)
        smap = self.map(case)
        name, _ = CASES[case]
        sim = replace(self.s.sim, record="full")
        out = {}
        for key, (v, f) in points.items():
            runs = {f"{Start.of(self.s.sim).label} (paper)": main[key]}
            rows = smap.start_results(v, f)
            seen = {rows[0]["attractor"]} if rows else set()
            for row in rows[1:]:
                if row["attractor"] >= 0 and row["attractor"] not in seen:
                    seen.add(row["attractor"])
                    start = Start(row["psi0"], row["delta0"])
                    runs[f"{start.label} ({row['classification']})"] = simulate(
                        self.model(name), self.params(case, V=v, Fz=f), start.options(sim))
            out[key] = runs
        return out


def case_label(case: str) -> str:
    """``case4a`` -> ``case 4a`` (how progress and the index name a case)."""
    return case.replace("case", "case ", 1)


def _valid(points: dict) -> dict:
    return {k: v for k, v in points.items() if v is not None}


def _fig_external(r: Reproducer, quick: bool) -> None:
    """Fig 5 and Figs 8-10, by the modules that own them (skipped with a note if absent)."""
    try:
        from .figures.friction_figure import FIG5_FILE, plot_figure5
    except ImportError:
        r.add("Fig. 5 (missing)", [], "", "analysis.figures.friction_figure is not installed")
    else:
        path = plot_figure5(r.out / FIG5_FILE)
        r.add("Fig. 5: Coulomb torque vs sigma", [Path(path)], "nlgshimmy friction-figure --out DIR",
              "coulomb9 T_CLM output (`--source eq19`: the paper's eq. 19)")
    try:
        from .figures.linear_charts import make_charts
    except ImportError:
        r.add("Figs. 8-10 (missing)", [], "", "analysis.figures.linear_charts is not installed")
    else:
        lin = r.model("linear5")
        paths = make_charts(r.out / "linear", quick=quick, params=lin.param_vector(r.pset("case2")))
        r.add("Figs. 8-10: linear stability map and design sensitivity (Case 1)",
              [Path(p) for p in paths if str(p).endswith(".png")],
              f"nlgshimmy charts {r.params_text('case2')}{' --quick' if quick else ''} --out DIR/linear",
              f"linear5, {r.params_text('case2')}; each curve is the critical Fz (lowest loss of "
              "stability as Fz grows) searched in [0, 200 kN] at V = 2-100 m/s, drawn where that "
              "crossing exists: a curve starts and stops where it leaves this interval (the caption under "
              "each panel says what lies beyond its ends)")


def _fig7(r: Reproducer) -> None:
    from .figures.nonlinear_figures import plot_amplitude_vs_velocity

    V = np.linspace(*r.s.v_grid[:2], r.s.n_line)
    curves, cmds = {}, []
    for case in ("case2", "case3"):
        name, _ = CASES[case]
        plan = plan_map(r.model(name), V, [r.s.fz_line], r.pset(case), sim=r.s.sim)
        line = run_map(plan, r.out / "maps" / f"fig7_{case}", workers=r.workers, scheduler=r.scheduler,
                       progress=r.progress, desc=f"Fig. 7 line, {case_label(case)} ({name})",
                       on_points=lambda n, name=name: r.advance(n, name))
        ds = line.dataset
        settled = np.isin(line.labels()[:, 0], ("stable", *SHIMMY))  # not growing / decaying at t_end
        curves[f"{name} ({case})"] = (V, ds["psi_amp"].values[:, 0], ds["delta_amp"].values[:, 0], settled)
        cmds.append(f"nlgshimmy map --model {name} {r.params_text(case)} "
                    f"--v-range {V[0]:g}:{V[-1]:g}:{V.size} --fz-range {r.s.fz_line:g}:{r.s.fz_line:g}:1 "
                    f"--out DIR/maps/fig7_{case}")
    path = r.out / "fig07_amplitude_vs_V.png"
    plot_amplitude_vs_velocity(curves, path, f"Fig. 7 style: amplitudes at Fz = {r.s.fz_line / 1e3:g} kN "
                               "(5th-order model vs the 9th-order model)")
    r.add("Fig. 7 style: shimmy amplitude vs V (5th- vs 9th-order model)", [path], "; ".join(cmds),
          f"Fz = {r.s.fz_line:g} N, {V.size} velocities; the paper's Thota et al. (2008) parameters "
          "are not given, so the check is against our own 5th-order model")


def _fig11(r: Reproducer) -> None:
    path = r.out / "fig11_case2_amplitudes.png"
    r.map("case2").plot_amplitudes(path, title=f"Fig. 11: shimmy amplitudes, {case_label('case2')} "
                                                f"({CASES['case2'][0]})")
    r.add("Fig. 11: amplitude surfaces and top views, Case 2 (nonlinear5)", [path], r.map_command("case2"),
          _sim_text(r.s))


def _boundary_figure(r: Reproducer, fig: str, cases: list[str], hist_case: str, title: str,
                     linearize: str | None = None) -> dict:
    """Region boundaries of the maps of ``cases`` (top) and time histories of ``hist_case`` at
    the figure's one point set (bottom), common to every map drawn; returns the points."""
    from .figures.nonlinear_figures import plot_point_histories, plot_region_boundaries

    V = r.map(cases[0]).dataset["V"].values
    lin = r.linear_boundary(V, linearize)
    pts = _valid(r.points(cases))
    maps = {f"{c} ({CASES[c][0]})": r.map(c) for c in cases}
    top = r.out / f"{fig}_boundaries.png"
    plot_region_boundaries(maps, top, linear=lin, points=pts, title=f"{title}: region boundaries")
    files = [top]
    if pts:
        bottom = r.out / f"{fig}_histories.png"
        hist = r.attractor_histories(hist_case, pts) if r.s.starts else r.histories(hist_case, pts)
        plot_point_histories(hist, bottom, title=f"{title}: time histories ({hist_case})")
        files.append(bottom)
    r.add(f"{title}", files, " ; ".join(r.map_command(c) for c in cases) +
          f" ; nlgshimmy simulate --model {CASES[hist_case][0]} {r.params_text(hist_case)} --velocity V "
          f"--fz FZ{r.start_text()} --out DIR",
          f"{_sim_text(r.s)}; {r.points_text(r.points(cases), cases)}; time histories: {hist_case}; "
          "linear boundary: linear5 eigenvalues"
          + (f" and the linearization of {linearize} (its moment arms are the exact kinematic ones, "
             "docs/model.md)" if linearize else ""))
    return pts


def _fig14_bottom(r: Reproducer, pts: dict, cases: list[str]) -> None:
    """Fig 14 bottom: Case 3 vs Case 4 at the points of Fig 14 top (the same point set)."""
    from .figures.nonlinear_figures import plot_rotational_comparison

    files = []
    for key, pt in pts.items():
        h3 = r.histories("case3", {key: pt})[key]
        h4 = r.histories("case4", {key: pt})[key]
        path = r.out / f"fig14_bottom_point{key}.png"
        plot_rotational_comparison({"Case 3 (nonlinear9)": h3, "Case 4 (coulomb9)": h4}, path, 4.0,
                                   f"Fig. 14 bottom: psi over the first 4 s at point {key} "
                                   f"(V = {pt[0]:.4g} m/s, Fz = {pt[1] / 1e3:.4g} kN)")
        files.append(path)
    r.add(f"Fig. 14 bottom: rotational response of Case 3 vs Case 4 at points {', '.join(pts) or '(none)'}",
          files, f"nlgshimmy simulate --model nonlinear9|coulomb9 {r.params_text('case4')} --velocity V "
          f"--fz FZ{r.start_text()} --out DIR",
          f"the points of Fig. 14 top: {r.points_text(r.points(cases), cases)}")


def _fig_rollout(r: Reproducer) -> None:
    """A landing roll-out under time-varying inputs (the shipped synthetic example) for Cases
    2 and 4, with the frozen-input linear margin under each response."""
    from dataclasses import replace

    from .figures.input_run_figure import plot_input_run
    from .linear.margin import margin_along
    from .nonlinear.inputs import ROLLOUT_EXAMPLE, InputSchedule

    inputs = InputSchedule.from_csv(ROLLOUT_EXAMPLE)
    sim = replace(r.s.sim, t_end=inputs.t_end, record="full")
    files, notes = [], []
    for case in ("case2", "case4"):
        name, _ = CASES[case]
        model, p = r.model(name), r.params(case)
        res = simulate(model, p, sim, inputs=inputs)
        margin = margin_along(model, p, inputs, t_end=sim.t_end)
        path = r.out / f"rollout_{case}.png"
        plot_input_run(res, margin, path, title=f"Landing roll-out, {case} ({name}): status {res.status}")
        files.append(path)
        psi = f"final-window psi_amp {res.metrics().psi_amp:.3g} rad" if res.status == "ok" else \
            f"stopped at t = {res.t_stop:g} s ({res.message})"
        notes.append(f"{case}: status {res.status}, {psi}, {margin.describe()}")
    r.add("Landing roll-out: response under time-varying inputs and the frozen-input linear margin", files,
          f"nlgshimmy simulate --model nonlinear5|coulomb9 {r.params_text('case4')} --inputs "
          f"model/data/{ROLLOUT_EXAMPLE.name} --out DIR",
          f"synthetic roll-out model/data/{ROLLOUT_EXAMPLE.name} of the nlgshimmy package "
          f"(docs/simulation.md, 'Time-varying inputs'), t_end {sim.t_end:g} s; " + "; ".join(notes))


def _fig_attractors(r: Reproducer) -> None:
    """Where the starts of the multi-start maps of Cases 2, 3, 4 found coexisting attractors."""
    from .figures.nonlinear_figures import plot_attractor_map

    files, notes = [], []
    for case in ("case2", "case3", "case4"):
        m = r.map(case)
        path = r.out / f"attractors_{case}.png"
        plot_attractor_map(m, path, title=f"Coexisting attractors, {case_label(case)} ({CASES[case][0]})")
        files.append(path)
        notes.append(f"{case}: {int(m.multistable().sum())} of {m.multistable().size} points multistable")
    r.add("Coexisting attractors: the paper's single-start class and the attractors of every start", files,
          " ; ".join(r.map_command(c) for c in ("case2", "case3", "case4")),
          f"starts {', '.join(s.label for s in (Start.of(r.s.sim), *r.s.starts))} "
          f"({1 + len(r.s.starts)} runs per point); " + "; ".join(notes)
          + "; multistable: more than one distinct attractor (docs/simulation.md, 'Coexisting attractors')")


def _starts_items(starts) -> list[str]:
    """``--starts`` items of ``starts`` (psi0 values, then delta0 values; one-angle starts)."""
    items = []
    for name in ("psi0", "delta0"):
        values = [getattr(s, name) for s in starts if getattr(s, name) != 0]
        if values:
            items.append(f"{name}={','.join(f'{v:g}' for v in values)}")
    return items


def _fig15(r: Reproducer) -> None:
    from .figures.nonlinear_figures import plot_region_boundaries

    what = {"case4": "Case 4", "case4a": "4a: F_s = 0", "case4b": "4b: mu / 2", "case4c": "4c: r_p / 2"}
    maps = {c: r.map(c) for c in what}
    path = r.out / "fig15_friction_subcases.png"
    plot_region_boundaries({what[c]: m for c, m in maps.items()}, path, split=True,
                           title="Fig. 15: friction sub-cases 4a-4c (coulomb9)")
    r.add("Fig. 15: stable and rotational-dominant regions of sub-cases 4a (F_s = 0), 4b (mu/2), 4c (r_p/2)",
          [path], " ; ".join(r.map_command(c) for c in maps), _sim_text(r.s))


def _sim_text(s: ReproduceSettings) -> str:
    o = s.sim
    return (f"V {_range(s.v_grid)} m/s x Fz {_range(s.fz_grid)} N; t_end {o.t_end:g} s, psi0 {o.psi0:g} "
            f"rad, 9th-order start {o.start!r}, window {o.window:g} s, {_integrator_text(o)}")


def _integrator_text(o: SimulationOptions) -> str:
    if o.integrator == "cvodes":
        return f"CVODES {o.method} rtol {o.reltol:g} atol {o.abstol:g}"
    stroke = f", stroke atol {o.stroke_abstol:g}" if o.stroke_abstol is not None else ""
    pair = {"auto": "Dormand-Prince 5(4), Rosenbrock ROS4 on stiff stretches",
            "explicit": "Dormand-Prince 5(4)", "implicit": "Rosenbrock ROS4"}[o.stiffness]
    return f"generated {pair}, rtol {o.reltol:g} atol {o.abstol:g}{stroke}"


def write_index(r: Reproducer, elapsed: float) -> Path:
    lines = ["# nlgshimmy: figures of Rahmani & Behdinan (seed paper)", "",
             f"Made by `nlgshimmy reproduce{' --quick' if r.s.v_grid[2] < 20 else ''}` in {elapsed:.0f} s. "
             "DIR below is this folder. Classes: stable if psi and delta amplitudes (half peak-to-peak, "
             "last window) are below the stable amplitude and not growing (else 'growing'); 'decaying' if "
             "larger but clearly decaying at t_end (not settled, no shimmy); otherwise rotational- or "
             "lateral-dominant. The stable (no-shimmy) regions of the figures are stable + decaying "
             "(docs/simulation.md). Region boundaries are at grid resolution: they are the 0.5 level of "
             "a 0/1 region mask interpolated between neighbouring grid points, so on a coarse grid (e.g. "
             "--quick) they are staircases and can show small spurious islands or closed loops (such as "
             "one near V = 55 m/s, Fz = 95 kN on the quick grid) that a finer grid removes. In each "
             "map's colour: its stable (no-shimmy) region shaded inside a solid line, its "
             "rotational-dominant region hatched inside a dashed line, its growing / onset points dotted, "
             "its diverged / failed points crossed; what a map leaves unmarked is its lateral-dominant "
             "shimmy (the legend draws each as drawn and names overlaps); Fig. 15 has one panel per "
             "sub-case with Case 4's outlines in black. Time-history panels name the class of their "
             "run; Fig. 7 draws the points still growing or decaying at t_end as open circles (their "
             "amplitude is where the response was then, not a settled one).",
             ""]
    for e in r.entries:
        lines += [f"## {e.figure}", "", f"- command: `{e.command}`" if e.command else "- command: (none)",
                  f"- settings: {e.settings}", ""]
        lines += [f"![{Path(f).stem}]({f})" for f in e.files] + [""]
    counts = {c: m.counts() for c, m in r._maps.items()}
    lines += ["## Region counts per map", "", "```", json.dumps(counts, indent=1), "```", ""]
    multi = {c: int(m.multistable().sum()) for c, m in r._maps.items() if m.multi_start}
    if multi:
        lines += ["## Multistable points per map (more than one attractor over the starts)", "", "```",
                  json.dumps(multi, indent=1), "```", ""]
    path = r.out / "index.md"
    path.write_text("\n".join(lines))
    return path


def reproduce(out_dir: str | Path, quick: bool = False, workers: int = 2, scheduler: str | None = None,
              progress: bool = True, points: dict | None = None,
              settings: ReproduceSettings | None = None, base=None,
              base_ref: str = DEFAULT_BASE, start: str | None = None, starts=None) -> Path:
    """Make every figure into ``out_dir``; returns the index page's path.

    ``starts``: extra :class:`~.nonlinear.attractors.Start` s of the case maps (multi-start
    maps, see the module docstring); None keeps ``settings``' (default: none).

    ``base`` (a ParameterSet of the nlg family, default Table 1) is the gear every case
    runs with; the friction sub-cases change it as the paper does (``SUBCASES``).
    ``base_ref`` is how the index page names it (a set name or file path).
    """
    if base is not None and base.family != "nlg":
        from ..model.parameters import ParameterError

        raise ParameterError(f"reproduce needs an nlg parameter set, {base.name!r} is {base.family!r}")
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = settings or (ReproduceSettings.quick() if quick else ReproduceSettings())
    if start is not None:  # the 9th-order runs' initial state ("paper" or "static")
        from dataclasses import replace

        s = replace(s, sim=replace(s.sim, start=start))
    if starts is not None:
        from dataclasses import replace

        s = replace(s, starts=tuple(x for x in starts if x != Start.of(s.sim)))
    r = Reproducer(out, s, workers, scheduler, progress, points, base, base_ref)
    prog = r.prog = StageProgress(_stage_costs(s, quick), bar=progress)
    finished = False
    try:
        with prog.stage(STAGES[0]):
            for name in MODELS:
                r.model(name)
        with prog.stage(STAGES[1]):
            _fig_external(r, quick)
        with prog.stage(STAGES[2]):
            _fig7(r)
        with prog.stage(STAGES[3]):
            _fig11(r)
        with prog.stage(STAGES[4]):
            _boundary_figure(r, "fig12", ["case2"], "case2", "Fig. 12: linear vs Case 2",
                             linearize="nonlinear5")
        with prog.stage(STAGES[5]):
            _boundary_figure(r, "fig13", ["case2", "case3"], "case3", "Fig. 13: linear, Case 2 and Case 3")
        fig14 = ["case3", "case4"]
        with prog.stage(STAGES[6]):
            pts = _boundary_figure(r, "fig14", fig14, "case4", "Fig. 14: linear, Case 3 and Case 4")
            _fig14_bottom(r, pts, fig14)
        with prog.stage(STAGES[7]):
            _fig15(r)
        with prog.stage(STAGES[8]):
            _fig_rollout(r)
        if s.starts:
            with prog.stage(STAGES[9]):
                _fig_attractors(r)
        finished = True
    finally:
        prog.close(finished)
    return write_index(r, time.perf_counter() - t0)


#: the stages of ``reproduce``, in order (progress names each)
STAGES = ("build models (derive and compile what is stale)",
          "Figs. 5, 8-10: Coulomb torque and linear charts (linear5)",
          "Fig. 7: amplitude lines, case 2 (nonlinear5) and case 3 (nonlinear9)",
          "Fig. 11: map case 2 (nonlinear5)",
          "Fig. 12: linear boundary and time histories, case 2",
          "Fig. 13: map case 3 (nonlinear9) and time histories",
          "Fig. 14: map case 4 (coulomb9), time histories, case 3 vs case 4",
          "Fig. 15: maps case 4a, 4b, 4c (coulomb9)",
          "Landing roll-out: cases 2 and 4 under time-varying inputs, frozen-input margin",
          "Coexisting attractors: cases 2, 3, 4 (figures from the multi-start maps)")


def _stage_costs(s: ReproduceSettings, quick: bool) -> dict[str, float]:
    """Estimated cost of each stage (unit: a nonlinear5 map point; see POINT_COST)."""
    from ..codegen.build import is_up_to_date

    n_map = int(s.v_grid[2]) * int(s.fz_grid[2])
    c5, c9, c4 = (POINT_COST[m] for m in ("nonlinear5", "nonlinear9", "coulomb9"))
    hist = 3 * HISTORY_COST
    costs = (sum(BUILD_COST[m] for m in MODELS if not is_up_to_date(m)),
             CHARTS_COST[0 if quick else 1],
             s.n_line * (c5 + c9) + 2 * MAP_COST,
             n_map * c5 + MAP_COST,
             hist * c5,
             n_map * c9 + MAP_COST + hist * c9,
             n_map * c4 + MAP_COST + hist * c4 + hist * (c9 + c4),
             3 * (n_map * c4 + MAP_COST),
             HISTORY_COST * (c5 + c4) + HISTORY_COST * (c5 + c9),  # two runs and their margins
             10.0 if s.starts else 0.0)
    runs = 1 + len(s.starts)  # the case maps run every start at every point
    costs = tuple(c * runs if k in (3, 5, 6, 7) else c for k, c in enumerate(costs))
    out = dict(zip(STAGES, costs, strict=True))
    if not s.starts:  # no attractor stage
        out.pop(STAGES[9])
    return out
