"""Shimmy maps: resume without recomputation, dask == local, metadata, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from nlgshimmy.analysis.nonlinear import maps
from nlgshimmy.analysis.nonlinear.attractors import RECOMMENDED_STARTS, parse_starts
from nlgshimmy.analysis.nonlinear.file_attrs import without_history
from nlgshimmy.analysis.nonlinear.maps import MapError, ShimmyMap, plan_map, run_map
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions
from nlgshimmy.analysis.nonlinear.sweep_backends import SchedulerError
from nlgshimmy.cli import main

SHORT = SimulationOptions(t_end=4.0, window=1.0)
V = np.linspace(10.0, 90.0, 4)
FZ = np.linspace(2e4, 2e5, 3)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, compiled):
    """An uninterrupted map of the small grid (serial)."""
    plan = plan_map(compiled("nonlinear5"), V, FZ, sim=SHORT)
    return run_map(plan, tmp_path_factory.mktemp("ref"), progress=False, chunk_size=2).dataset


class _Interrupt(KeyboardInterrupt):
    """Ctrl-C in the middle of a map (an exception of a chunk is a failed chunk, not an interrupt)."""


def test_interrupted_map_resumes_exactly_without_recomputing(tmp_path, compiled, monkeypatch, reference):
    plan = plan_map(compiled("nonlinear5"), V, FZ, sim=SHORT)
    computed: list[int] = []
    real = maps.compute_chunk

    def counting(manifest, cid, P, sim, met, fail_after=[2]):  # noqa: B006 (a shared counter)
        if fail_after[0] == 0:
            raise _Interrupt
        fail_after[0] -= 1
        computed.extend(P[:, 0].tolist())
        return real(manifest, cid, P, sim, met)

    monkeypatch.setattr(maps, "compute_chunk", counting)
    with pytest.raises(_Interrupt):
        run_map(plan, tmp_path, progress=False, chunk_size=3)
    assert len(computed) == 6 and not (tmp_path / "map.nc").exists()
    assert len(list((tmp_path / "partial").glob("chunk-*.npz"))) == 2

    def counting_all(manifest, cid, P, sim, met):
        computed.extend(P[:, 0].tolist())
        return real(manifest, cid, P, sim, met)

    monkeypatch.setattr(maps, "compute_chunk", counting_all)
    result = run_map(plan, tmp_path, progress=False, chunk_size=3)
    assert len(computed) == V.size * FZ.size  # every point exactly once over both runs
    xr.testing.assert_identical(without_history(result.dataset), without_history(reference))
    saved = ShimmyMap.load(tmp_path / "map.nc").dataset
    xr.testing.assert_identical(without_history(saved), without_history(reference))
    n_before = len(computed)
    run_map(plan, tmp_path, progress=False)  # complete: nothing recomputed
    assert len(computed) == n_before


def test_dask_and_process_pool_give_the_serial_dataset(tmp_path, compiled, reference):
    from dask.distributed import LocalCluster

    plan = plan_map(compiled("nonlinear5"), V, FZ, sim=SHORT)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        on_dask = run_map(plan, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False,
                          chunk_size=2)
    xr.testing.assert_identical(without_history(on_dask.dataset), without_history(reference))
    on_pool = run_map(plan, tmp_path / "pool", workers=2, progress=False, chunk_size=5)
    xr.testing.assert_identical(without_history(on_pool.dataset), without_history(reference))


def test_map_metadata_and_regions(reference, compiled):
    ds = reference
    m = compiled("nonlinear5")
    assert ds.attrs["model"] == "nonlinear5" and ds.attrs["model_hash"] == m.hash
    assert 'name = "seed-table1"' in ds.attrs["parameter_set"]
    assert {"version_numpy", "version_scipy", "version_casadi", "version_xarray"} <= set(ds.attrs)
    assert ds["psi_amp"].dims == ("V", "Fz") and ds["psi_amp"].attrs["units"] == "rad"
    assert ds["classification"].attrs["flag_meanings"].split()[0] == "stable"
    smap = ShimmyMap(ds)
    labels = smap.labels()
    assert labels[0, 0] == "stable" and labels[0, -1] == "rotational-dominant"  # low Fz / high Fz
    assert np.all(np.isfinite(ds["psi_amp"].values[ds["status"].values == 0]))
    # the integrator's work per point, as the run reported it (Dormand-Prince: >= 6 f per step)
    P = plan_map(m, V[:1], FZ[:1], sim=SHORT).point_params(np.array([0]))
    from nlgshimmy.analysis.nonlinear.simulate import simulate

    one = simulate(m, P[0], SHORT).counters
    assert int(ds["n_steps"].values[0, 0]) == one["steps"] > 0
    assert int(ds["n_f_evals"].values[0, 0]) == one["f_evals"] >= 6 * one["steps"]
    assert int(ds["n_layer_crossings"].values.max()) == 0  # nonlinear5 declares no switching output


def test_a_different_map_in_the_same_folder_is_refused(tmp_path, compiled):
    m = compiled("nonlinear5")
    run_map(plan_map(m, [20.0], [5e4], sim=SHORT), tmp_path, progress=False)
    with pytest.raises(MapError, match="different settings") as info:
        run_map(plan_map(m, [20.0], [6e4], sim=SHORT), tmp_path, progress=False)
    assert "changed: Fz [50000.0] -> [60000.0])" in str(info.value)
    assert "model_hash" not in str(info.value)  # only what differs
    with pytest.raises(MapError, match=r"changed: simulation \(t_end 4.0 -> 3.0\)"):
        run_map(plan_map(m, [20.0], [5e4], sim=SimulationOptions(t_end=3.0, window=1.0)), tmp_path,
                progress=False)


def test_chunk_size_below_1_is_refused(compiled):
    plan = plan_map(compiled("nonlinear5"), [20.0], [5e4], sim=SHORT)
    with pytest.raises(MapError, match="chunk_size = 0 points per task is outside its valid range"):
        run_map(plan, None, chunk_size=0, progress=False)


@pytest.mark.parametrize("name", ["V", "Fz"])
def test_an_override_of_a_swept_parameter_is_refused(compiled, name):
    with pytest.raises(MapError, match=f"overrides set {name}, which the map sweeps"):
        plan_map(compiled("nonlinear5"), [20.0], [5e4], overrides={name: 30.0})


@pytest.mark.parametrize("v, fz, match", [([], [1e4], "no points"), ([30.0, 20.0], [1e4], "increasing"),
                                          ([10.0], [-5.0], "Fz"), ([0.0], [1e4], "'V'")])
def test_bad_grids(compiled, v, fz, match):
    with pytest.raises(ValueError, match=match):
        plan_map(compiled("nonlinear5"), v, fz)


def test_unreachable_scheduler_is_a_clear_error(compiled):
    plan = plan_map(compiled("nonlinear5"), [20.0], [5e4], sim=SHORT)
    with pytest.raises(SchedulerError, match="cannot reach the dask scheduler at 'tcp://127.0.0.1:1'"):
        run_map(plan, None, scheduler="tcp://127.0.0.1:1", timeout=1.0, progress=False)


def test_a_failed_scheduler_leaves_no_default_dask_client():
    from dask.distributed import default_client

    from nlgshimmy.analysis.nonlinear.sweep_backends import make_backend

    with pytest.raises(SchedulerError, match="not a dask scheduler address"):
        make_backend(scheduler="notanaddress", timeout=1.0)
    with pytest.raises(ValueError, match="No clients found"):  # else xarray locks through it
        default_client()


@pytest.mark.parametrize("argv, message", [
    (["--v-range", "50:10:5", "--fz-range", "1e4:2e5:3"], "inverted"),
    (["--v-range", "10:50:0", "--fz-range", "1e4:2e5:3"], "the count n = 0 is outside its valid range"),
    (["--v-range", "10:50:2", "--fz-range", "1e4:2e5:2", "--scheduler", "tcp://127.0.0.1:1",
      "--timeout", "1"], "cannot reach"),
    (["--v-range", "10:50:2", "--fz-range", "1e4:2e5:2", "--chunk-size", "0"],
     "--chunk-size must be an integer >= 1"),
    (["--v-range", "10:50:2", "--fz-range", "1e4:2e5:2", "--scheduler", "notanaddress"],
     "--scheduler 'notanaddress' is not a dask scheduler address (missing port number"),
    (["--v-range", "10:50:2", "--fz-range", "1e4:2e5:2", "--starts", "psi0=0.01", "theta0=0.1"],
     "--starts item 'theta0=0.1' is not NAME=V1,V2,... with NAME psi0 or delta0"),
    (["--v-range", "10:50:2", "--fz-range", "1e4:2e5:2", "--starts", "delta0=0.7"],
     "delta0 = 0.7 rad is outside its valid range (-0.5, 0.5) rad"),
])
def test_map_command_bad_input(tmp_path, capsys, argv, message):
    rc = main(["map", "--model", "nonlinear5", *argv, "--out", str(tmp_path), "--no-progress"])
    assert rc == 2 and message in capsys.readouterr().err


def test_map_command_writes_netcdf_and_plot(tmp_path, capsys):
    rc = main(["map", "--model", "nonlinear5", "--v-range", "20:80:2", "--fz-range", "3e4:1.8e5:2",
               "--t-end", "3", "--window", "1", "--workers", "1", "--out", str(tmp_path), "--no-progress"])
    assert rc == 0 and "4 points" in capsys.readouterr().out
    ds = ShimmyMap.load(tmp_path / "map.nc").dataset
    assert ds.sizes == {"V": 2, "Fz": 2} and (tmp_path / "amplitudes.png").exists()


def test_points_are_in_their_regions_and_figures_are_drawn(tmp_path, reference):
    from nlgshimmy.analysis.figures import nonlinear_figures as nf

    smap = ShimmyMap(reference)
    labels, V, F = smap.labels(), reference["V"].values, reference["Fz"].values
    points = smap.pick_points(interior=False)  # a 4 x 3 grid has only 2 interior points
    for key, cls in maps.POINT_CLASSES:
        if points[key] is not None:
            i, j = np.searchsorted(V, points[key][0]), np.searchsorted(F, points[key][1])
            assert labels[i, j] == cls
    assert points["A"] is not None and points["B"] is not None
    nf.plot_amplitude_surfaces(smap, tmp_path / "fig11.png")
    nf.plot_region_boundaries({"case2": smap, "again": smap}, tmp_path / "fig12.png",
                              linear=(V, np.full(V.size, 6e4)), points=points)
    nf.plot_region_boundaries({"case2": smap}, tmp_path / "fig15.png", split=True)
    for name in ("fig11", "fig12", "fig15"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000


def test_region_figure_legend_shows_what_is_drawn(reference):
    """Each map's stable-region entry carries the map's own fill colour (it was one grey patch
    for all), the overlap of two maps' fills is named, the rotational-dominant entry is
    hatched like its region; the split figure has one panel per map; amplitude cells end at
    the grid and a user's map is not titled as the paper's figure."""
    import matplotlib
    from matplotlib.colors import to_rgb

    from nlgshimmy.analysis.figures import nonlinear_figures as nf

    smap = ShimmyMap(reference)
    fig = nf.plot_region_boundaries({"one": smap, "two": smap})
    legend = fig.axes[0].get_legend()
    texts = [t.get_text() for t in legend.get_texts()]
    colours = [c["color"] for c in matplotlib.rcParams["axes.prop_cycle"]]
    for name in ("one", "two"):
        assert f"{name}: stable (no shimmy), shaded inside the solid line" in texts
        assert f"{name}: rotational-dominant shimmy, hatched inside the dashed line" in texts
    overlap = [t for t in texts if t.startswith("colours mixed where the stable regions overlap")]
    assert overlap == ["colours mixed where the stable regions overlap: stable in one and two"]
    assert not any("shaded: stable" in t for t in texts)  # the old grey entry
    fills = [c for c in fig.axes[0].collections if c.get_alpha() == nf.REGION_SHADE]
    assert [to_rgb(c.get_facecolor()[0]) for c in fills] == [to_rgb(colours[1]), to_rgb(colours[2])]
    assert "rotational-dominant" in smap.labels()
    hatches = {h for c in fig.axes[0].collections for h in (getattr(c, "hatches", None) or [])}
    assert set(nf.ROTATIONAL_HATCHES[:2]) <= hatches  # one pattern per map: overlaps show both

    split = nf.plot_region_boundaries({"a": smap, "b": smap, "c": smap}, split=True)
    assert [ax.get_title() for ax in split.axes if ax.get_visible()] == ["a", "b", "c"]

    amp = smap.plot_amplitudes()
    V, F = reference["V"].values, reference["Fz"].values / 1e3
    x, y = amp.axes[0].collections[0].get_coordinates().T
    assert (x.min(), x.max()) == (V[0], V[-1]) and (y.min(), y.max()) == pytest.approx((F[0], F[-1]))
    assert "Fig. 11" not in amp.get_suptitle() and amp.get_suptitle().startswith("shimmy amplitudes")


@pytest.mark.parametrize("keep, swept", [({"Fz": [0]}, "V"), ({"V": [1]}, "Fz")])
def test_one_row_map_plots_amplitude_lines(tmp_path, reference, keep, swept):
    row = ShimmyMap(reference.isel(keep))
    fig = row.plot_amplitudes(tmp_path / "amplitudes.png")
    assert len(fig.axes) == 2  # two line panels, not four empty surfaces
    for ax, var in zip(fig.axes, ("psi_amp", "delta_amp"), strict=True):
        (line,) = ax.get_lines()
        np.testing.assert_array_equal(line.get_ydata(), row.dataset[var].values.ravel())
    assert swept in fig.axes[0].get_xlabel() and (tmp_path / "amplitudes.png").stat().st_size > 10_000
    assert ShimmyMap(reference.isel(V=[0], Fz=[0])).plot_amplitudes(tmp_path / "one.png") is None


def _synthetic_map(rows: list[str], growth=None) -> ShimmyMap:
    """A map from text rows (one per V, one char per Fz: . stable, R rotational, L lateral,
    d decaying)."""
    code = {".": "stable", "R": "rotational-dominant", "L": "lateral-dominant", "d": "decaying"}
    lab = np.array([[maps.CLASSES.index(code[c]) for c in row] for row in rows], dtype=np.int8)
    g = np.zeros(lab.shape) if growth is None else np.asarray(growth, dtype=float)
    ds = xr.Dataset({"classification": (("V", "Fz"), lab), "growth_rate": (("V", "Fz"), g)},
                    coords={"V": 10.0 * np.arange(1, lab.shape[0] + 1),
                            "Fz": 1e4 * np.arange(1, lab.shape[1] + 1)},
                    attrs={"model": "synthetic", "metric_options": json.dumps({"growth_tol": 0.01})})
    return ShimmyMap(ds)


def test_points_are_settled_interior_points_never_a_corner():
    rows = ["R......",  # one row per V (10..70 m/s), one char per Fz (10..70 kN)
            "RR.....",  # B region: corner (10 m/s, 10 kN), edge, interior (20, 20) and (30, 20)
            ".R.....",
            "....LLL",  # C region: a 4 x 3 block at the high-Fz edge
            "....LLL",
            "....LLL",
            "....LLL"]
    growth = np.zeros((7, 7))
    growth[0, 1:] = np.nan  # fully decayed stable points carry no growth rate: settled
    growth[1, 3] = -0.5     # stable and still decaying: settled (it stays stable)
    growth[4, 5] = 0.05     # the deepest lateral point is still growing: not settled
    smap = _synthetic_map(rows, growth)
    labels = smap.labels()
    points = smap.pick_points()
    assert points["B"] == (20.0, 2e4)  # interior, nearest the region's centroid; never the corner
    assert points["C"] is not None and points["C"] != (50.0, 6e4)
    for key, cls in maps.POINT_CLASSES:
        v, f = points[key]
        i, j = int(v / 10) - 1, int(f / 1e4) - 1
        assert labels[i, j] == cls and 0 < i < 6 and 0 < j < 6  # in its region, off the edges
        assert cls == "stable" or abs(growth[i, j]) < 0.01  # a settled limit cycle
    growth[3:, 4:] = 0.05  # every lateral point still growing: no point C
    assert _synthetic_map(rows, growth).pick_points()["C"] is None
    growth[3:, 6] = 0.0
    assert _synthetic_map(rows, growth).pick_points()["C"] is None  # settled, but only on the edge
    assert _synthetic_map(rows, growth).pick_points(interior=False)["C"][1] == 7e4


def test_common_points_are_valid_in_every_map_of_a_figure():
    a = _synthetic_map(["......", ".RRR..", ".RRR..", ".RRR..", "......", "......"])
    b = _synthetic_map(["......", "......", "..RR..", "..RR..", ".RR...", "......"])
    assert a.pick_points()["B"] == (30.0, 3e4)  # centre of a's 3 x 3 block
    points = maps.common_points({"case3": a, "case4": b})
    v, f = points["B"]
    i, j = int(v / 10) - 1, int(f / 1e4) - 1
    assert a.labels()[i, j] == b.labels()[i, j] == "rotational-dominant"
    assert points == maps.pick_points([a, b]) and points["C"] is None
    assert maps.common_points([a, b], points={"A": (1.0, 2.0)}) == {"A": (1.0, 2.0)}


def test_decaying_points_are_in_the_stable_region_but_never_point_a():
    from nlgshimmy.analysis.figures.nonlinear_figures import region_mask

    rows = ["RRRRRRR",
            "R.....R",
            "R.....R",
            "R..d..R",  # a decaying point at the centre: no shimmy, but not settled
            "R.....R",
            "R.....R",
            "RRRRRRR"]
    growth = np.zeros((7, 7))
    growth[3, 3] = -0.5
    smap = _synthetic_map(rows, growth)
    stable = region_mask(smap, "stable")
    assert stable[3, 3] == 1.0 and stable.sum() == 25 and region_mask(smap, "unstable").sum() == 24
    a = smap.pick_points()["A"]
    i, j = int(a[0] / 10) - 1, int(a[1] / 1e4) - 1
    # a stable point next to the centre: the decaying point is inside the region (it would be a
    # hole pushing A to a diagonal (2, 2)-type point otherwise), and is never A itself
    assert smap.labels()[i, j] == "stable" and abs(i - 3) + abs(j - 3) == 1
    only_decaying = _synthetic_map(["RRRRR", "RdddR", "RdddR", "RdddR", "RRRRR"], np.full((5, 5), -0.5))
    assert only_decaying.pick_points()["A"] is None


def test_reproduce_writes_every_figure_and_an_index(tmp_path, capsys):
    from nlgshimmy.analysis.reproduce import STAGES, ReproduceSettings, reproduce

    tiny = ReproduceSettings(v_grid=(10.0, 90.0, 3), fz_grid=(2e4, 2e5, 3), n_line=3,
                             sim=SimulationOptions(t_end=3.0, window=1.0))
    index = reproduce(tmp_path, workers=1, progress=True, settings=tiny,
                      points={"A": (10.0, 2e4), "B": (50.0, 2e5)}, starts=parse_starts("psi0=0.2"))
    err = capsys.readouterr().err  # progress: every stage and every map named
    for k, label in enumerate(STAGES, start=1):
        assert f"[{k}/{len(STAGES)}] {label}" in err
    for bar in ("map case 2 (nonlinear5)", "map case 3 (nonlinear9)", "map case 4 (coulomb9)",
                "map case 4a (coulomb9)", "map case 4b (coulomb9)", "map case 4c (coulomb9)",
                "Fig. 7 line, case 3 (nonlinear9)", f"reproduce, stage {len(STAGES)}/{len(STAGES)}",
                "done in"):
        assert bar in err, bar
    text = index.read_text()
    assert "nlgshimmy friction-figure --out DIR" in text and "python -c" not in text
    assert "grid resolution" in text and "V = 55 m/s, Fz = 95 kN" in text
    for fig in ("Fig. 5", "Fig. 7", "Fig. 11", "Fig. 12", "Fig. 13", "Fig. 14", "Fig. 15",
                "Landing roll-out", "Coexisting attractors", "Multistable points per map"):
        assert fig in text
    for png in ("fig07_amplitude_vs_V", "fig11_case2_amplitudes", "fig12_boundaries", "fig13_histories",
                "fig14_bottom_pointB", "fig15_friction_subcases", "rollout_case2", "rollout_case4",
                "attractors_case2", "attractors_case4"):
        assert (tmp_path / f"{png}.png").exists() and f"({png}.png)" in text
    assert "--starts psi0=0.2 --out DIR/maps/case4" in text and "2 runs per point" in text
    assert ShimmyMap.load(tmp_path / "maps" / "case3" / "map.nc").dataset.sizes["start"] == 2
    assert (tmp_path / "maps" / "case4a" / "map.nc").exists()
    assert "deepest" not in text and text.count("given by --points") >= 4  # Figs 12-14 + 14 bottom


def test_reproduce_uses_one_point_set_common_to_every_map_of_a_figure(tmp_path):
    from nlgshimmy.analysis.reproduce import Reproducer, ReproduceSettings

    a = _synthetic_map(["......", ".RRR..", ".RRR..", ".RRR..", "......", "......"])
    b = _synthetic_map(["......", "......", "..RR..", "..RR..", ".RR...", "......"])
    r = Reproducer(tmp_path, ReproduceSettings(), 1, None, False, None)
    r._maps = {"case3": a, "case4": b}
    points = r.points(["case3", "case4"])
    assert points == maps.common_points([a, b])
    i, j = int(points["B"][0] / 10) - 1, int(points["B"][1] / 1e4) - 1
    assert a.labels()[i, j] == b.labels()[i, j] == "rotational-dominant"
    assert "deepest" in r.points_text(points, ["case3", "case4"])
    user = Reproducer(tmp_path, ReproduceSettings(), 1, None, False, {"B": (30.0, 3e4)})
    user._maps = r._maps
    assert user.points(["case3", "case4"]) == {"B": (30.0, 3e4)}
    assert "deepest" not in user.points_text(user.points(["case3"]), ["case3"])


def test_friction_subcases_follow_the_base_set(tmp_path):
    """With Table 1 the sub-cases equal the built-in seed-case4a/b/c; with a user's gear they
    change that gear as the paper does (F_s = 0, mu / 2, r_p / 2), and the index shows how."""
    from nlgshimmy.analysis.reproduce import Reproducer, ReproduceSettings, case_parameters
    from nlgshimmy.model.parameters import load_parameter_set

    for case in ("case4a", "case4b", "case4c"):
        assert case_parameters(case).values == load_parameter_set(f"seed-{case}").values
    gear = load_parameter_set("seed-table1").with_values(mu=0.12, r_p=0.09, F_s=7000.0)
    r = Reproducer(tmp_path, ReproduceSettings(), 1, None, False, None, gear, "my.toml")
    assert r.pset("case4")["mu"] == 0.12
    assert r.pset("case4b")["mu"] == pytest.approx(0.06) and r.pset("case4b")["r_p"] == 0.09
    assert r.pset("case4c")["r_p"] == pytest.approx(0.045) and r.pset("case4a")["F_s"] == 0.0
    assert r.params_text("case4b") == "--params my.toml --set mu=0.06"
    assert r.params(case="case2", V=30.0, Fz=5e4).shape == (len(r.model("nonlinear5").param_names),)


def test_reproduce_command_refuses_a_bad_base(tmp_path, capsys):
    from nlgshimmy.cli import main

    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--set", "k_spi=1"]) == 2
    assert "k_spi" in capsys.readouterr().err


# --- several starts per point ------------------------------------------------------------------

STARTS = parse_starts(RECOMMENDED_STARTS)  # psi0 = 0.01, 0.05, 0.2 and delta0 = 0.01 (+ the paper's 0.02)


@pytest.mark.parametrize("model", ["coulomb9", "nonlinear9"])
@pytest.mark.parametrize("damping", [0.0, None])
def test_a_multi_start_map_at_30_ms_120_kn_finds_the_rotational_and_the_lateral_cycle(tmp_path, compiled,
                                                                                      model, damping):
    """Both airframe-loaded 9th-order formulations at V = 30 m/s, Fz = 120 kN: a rotational
    cycle (psi ~0.11 / 0.14 rad, 10.5 Hz) and a lateral one (delta ~0.025 rad, 17.3 Hz)
    coexist, with the vertical tyre damping off (ratio 0) and with the default (0.05; the
    amplitudes change by 2-25 %: psi 0.105 / 0.136 rad rotational, delta 0.024 rad lateral).
    The paper's start (psi0 = 0.02) reaches the lateral one in coulomb9 and the rotational one
    in nonlinear9; the map keeps that single-start class and adds both attractors with the
    starts reaching each. (Damping on, coulomb9's psi0 = 0.01 start is still changing at
    t = 30 s: unresolved.)"""
    m = compiled(model)
    overrides = {} if damping is None else {"tyre_damping_ratio": damping}
    plan = plan_map(m, [30.0], [120e3], overrides=overrides, starts=STARTS)
    assert plan.runs_per_point == 5
    shimmy = run_map(plan, tmp_path, progress=False)
    ds = ShimmyMap.load(tmp_path / "map.nc").dataset
    assert int(ds["n_attractors"].values[0, 0]) == 2 and shimmy.multistable()[0, 0]
    assert shimmy.attractor_labels()[0, 0] == "rotational-dominant + lateral-dominant"
    cls = [maps.CLASSES[c] for c in ds["attractor_classification"].values[0, 0]]
    rot, lat = cls.index("rotational-dominant"), cls.index("lateral-dominant")
    assert 0.09 < ds["attractor_psi_amp"].values[0, 0, rot] < 0.16
    assert 0.02 < ds["attractor_delta_amp"].values[0, 0, lat] < 0.03
    freq = ds["attractor_frequency"].values[0, 0]
    assert 10.0 < freq[rot] < 11.0 and 17.0 < freq[lat] < 17.6
    reached = ds["start_attractor"].values[0, 0]
    psi0, delta0 = ds["start_psi0"].values, ds["start_delta0"].values
    assert reached[list(psi0).index(0.2)] == rot and reached[list(delta0).index(0.01)] == lat
    unresolved = 1 if (model, damping) == ("coulomb9", None) else 0
    assert int(ds["attractor_n_starts"].values[0, 0].sum()) == 5 - unresolved
    # the paper's single start (index 0) is the map's class, as in a single-start map
    assert psi0[0] == 0.02 and ds["classification"].values[0, 0] == ds["start_classification"].values[0, 0, 0]
    expected = {"coulomb9": "lateral-dominant", "nonlinear9": "rotational-dominant"}[model]
    assert shimmy.labels()[0, 0] == expected
    assert [r["attractor"] for r in shimmy.start_results(30.0, 120e3)] == list(reached)
    from nlgshimmy.analysis.figures import nonlinear_figures as nf

    assert nf.region_mask(shimmy, "multistable")[0, 0] == 1.0
    fig = nf.plot_attractor_map(shimmy, tmp_path / "attractors.png")
    legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert legend == ["rotational-dominant + lateral-dominant (1)"]


def test_a_multi_start_map_resumes_per_point_and_retries_a_failed_start(tmp_path, compiled, monkeypatch):
    """Interrupted after two chunks, the multi-start map computes only the missing points (every
    start of a point in its chunk) and equals the uninterrupted map; a point of which one start
    failed is computed again."""
    starts = parse_starts("psi0=0.05 delta0=0.01")
    plan = plan_map(compiled("nonlinear5"), V, FZ, sim=SHORT, starts=starts)
    whole = run_map(plan, tmp_path / "whole", progress=False, chunk_size=3).dataset
    assert whole.sizes["start"] == 3 and whole["start_psi_amp"].dims == ("V", "Fz", "start")
    computed: list[tuple] = []
    real = maps.compute_chunk

    def counting(manifest, cid, P, sim, met, starts_, stop_after=[2]):  # noqa: B006 (a shared counter)
        if stop_after[0] == 0:
            raise _Interrupt
        stop_after[0] -= 1
        out = real(manifest, cid, P, sim, met, starts_)
        computed.extend(map(tuple, P[:, :2].tolist()))
        if cid == 0:  # one start of the first point failed: that point is retried
            out["start_status"][0, 2] = maps.FAILED
        return out

    monkeypatch.setattr(maps, "compute_chunk", counting)
    with pytest.raises(_Interrupt):
        run_map(plan, tmp_path / "resumed", progress=False, chunk_size=3)
    monkeypatch.setattr(maps, "compute_chunk", lambda *a: (computed.extend(map(tuple, a[2][:, :2].tolist())),
                                                           real(*a))[1])
    result = run_map(plan, tmp_path / "resumed", progress=False, chunk_size=3)
    first = (V[0], FZ[0])
    assert computed.count(first) == 2 and len(computed) == V.size * FZ.size + 1
    xr.testing.assert_identical(without_history(result.dataset), without_history(whole))
    with pytest.raises(MapError, match="changed: starts"):  # other starts: another map
        run_map(plan_map(compiled("nonlinear5"), V, FZ, sim=SHORT, starts=starts[:1]), tmp_path / "whole",
                progress=False)


def test_a_lateral_start_on_a_model_without_delta_is_refused(compiled):
    with pytest.raises(MapError, match="starts delta0=0.01: model somieski1997 has no lateral state delta"):
        plan_map(compiled("somieski1997"), [10.0], [9e3], starts=parse_starts("delta0=0.01"))


def test_a_task_runs_its_points_longest_first_and_records_each_in_its_place(compiled):
    """compute_chunk puts its points into the SIMD lanes in decreasing Fz (maps.longest_first)
    and keeps only the metrics' outputs: every point's record is that of simulate at it."""
    from nlgshimmy.analysis.nonlinear.metrics import MetricOptions
    from nlgshimmy.analysis.nonlinear.simulate import simulate

    m = compiled("coulomb9")
    P = np.array([m.param_vector(V=v, Fz=f) for v, f in [(30, 5e4), (60, 2e5), (90, 1e5), (20, 1.5e5)]])
    np.testing.assert_array_equal(maps.longest_first(m, P), [1, 3, 2, 0])
    sim, met = SimulationOptions(t_end=3.0, window=1.0), MetricOptions()
    out = maps.compute_chunk(maps.manifest_path(m), 0, P, sim, met)
    for i, p in enumerate(P):
        r = simulate(m, p, sim)
        np.testing.assert_array_equal(out["metrics"][i], r.metrics(met).values())
        assert out["n_steps"][i] == r.counters["steps"] and out["t_stop"][i] == r.t_stop
