"""Stability atlas and the cycles / atlas command line."""

from __future__ import annotations

import numpy as np
import pytest

from nlgshimmy.analysis.bifurcation.atlas import REGIONS, StabilityAtlas, stability_atlas
from nlgshimmy.analysis.linear.boundary import stability_boundary
from nlgshimmy.cli import main


def test_small_atlas_regions_follow_the_hopf_curves(compiled, tmp_path):
    """nonlinear5, V 8..40 m/s x Fz 80..100 kN: straight rolling is stable exactly below the
    lateral Hopf curve (the boundary's), shimmy above; no fold of cycles (soft onsets)."""
    m = compiled("nonlinear5")
    p = m.param_vector()
    atlas = stability_atlas(m, p, (8.0, 40.0), (8e4, 1e5), n_slices=2, n_v=40, verify=1)
    assert {c["mode"] for c in atlas.hopf_curves} >= {"lateral"}
    assert all(set(c["criticality"]) == {"supercritical"} for c in atlas.hopf_curves)
    assert atlas.fold_curves == [] and not any(s["kind"] == "LPC" for s in atlas.special)
    lab = atlas.labels()
    crit = stability_boundary(m, atlas.v, p=p, locate_range=(0.0, 2e5)).critical()
    for j, fz in enumerate(atlas.fz):  # stable <=> below the critical Fz at each V
        stable = lab[:, j] == "stable"
        assert np.array_equal(stable, fz < crit)
        assert not np.any(lab[:, j] == "not computed")
        assert np.all(np.isin(lab[~stable, j], REGIONS[2:6]))
    back = StabilityAtlas.load(atlas.save(tmp_path / "a.nc"))
    assert np.array_equal(back.regions, atlas.regions) and back.model_hash == m.hash
    assert len(back.hopf_curves) == len(atlas.hopf_curves)
    # one point of every region checked by multi-start runs; stable points decay from every start
    rec = back.verification
    assert set(rec["by_region"]) == set(atlas.counts()) and rec["checked"] == len(atlas.counts())
    assert rec["by_region"]["stable"] == [1, 1]
    assert rec["agree"] + len(rec["disagree"]) + len(rec["inconclusive"]) == rec["checked"]
    assert "verification by time integration" in back.summary()


def test_cli_cycles_writes_branch(tmp_path, capsys):
    assert main(["cycles", "--model", "nonlinear5", "--at", "8", "--set", "Fz=1e5", "--range",
                 "1:100", "--max-steps", "15", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "start Hopf point at V = 8.0173" in out and "torsional" in out
    assert (tmp_path / "cycles.nc").is_file() and (tmp_path / "cycles.png").is_file()


@pytest.mark.parametrize("argv, match", [
    (["cycles", "--model", "nonlinear5", "--at", "8", "--free", "nope"], "--free 'nope'"),
    (["cycles", "--model", "nonlinear5", "--at", "8", "--ntst", "2"], "ntst = 2"),
    (["cycles", "--model", "nonlinear5", "--at", "8", "--range", "10:1"], "inverted range"),
    (["cycles", "--model", "nonlinear5", "--at", "8", "--set", "V=3"], "conflicts with --at"),
    (["atlas", "--model", "nonlinear5", "--v-range", "0:10"], "--v-range must be > 0"),
    (["atlas", "--model", "nonlinear5", "--slices", "1"], "--slices must be >= 2"),
    (["atlas", "--model", "nonlinear5", "--hopf-scan", "1"], "--hopf-scan must be >= 2"),
    (["atlas", "--model", "nonlinear5", "--verify", "-1"], "--verify must be >= 0"),
])
def test_cli_bad_input_is_a_clear_error(tmp_path, capsys, argv, match):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert match in capsys.readouterr().err


def test_cli_cycles_without_a_cycle_exits_1(tmp_path, capsys):
    """A settled run at a stable point has no cycle to start from: exit 1 with the reason."""
    assert main(["cycles", "--model", "nonlinear5", "--start", "simulation", "--at", "20",
                 "--set", "Fz=2e4", "--out", str(tmp_path)]) == 1
    assert "settled to the equilibrium" in capsys.readouterr().err


def _klambda3_atlas(compiled, **kw):
    from nlgshimmy.analysis.bifurcation.cycles import CycleSettings
    from nlgshimmy.model.parameters import load_parameter_set

    m = compiled("nonlinear5")
    p = m.param_vector(load_parameter_set("seed-table1-klambda3"))
    settings = CycleSettings(ntst=30, h0=0.05, h_max=0.4, max_steps=40)
    return m, stability_atlas(m, p, settings=settings, fold_curves=False, **kw)


def test_klambda3_atlas_finds_the_gh_point_and_the_hidden_bistability(compiled):
    """k_lambda = 3: the torsional Hopf curve turns subcritical at a GH point near
    (13.25 m/s, 35.45 kN) (`hopf` finds it at 13.2469 m/s, 35453 N). At V = 11.2 m/s,
    Fz = 73.3 kN the equilibrium is stable and a large torsional cycle (psi ~ 1.08 rad) is
    stable too: a cycle that the branch from the Hopf point misses, found from a settled run.
    Multi-start time integration there shows the same (the --verify check)."""
    from nlgshimmy.analysis.bifurcation.settled_runs import check_point

    m, atlas = _klambda3_atlas(compiled, v_range=(10.0, 14.0), fz_range=(3e4, 7.3333e4),
                               n_slices=2, n_v=51, probes=1, hopf_scan=3)
    gh = [s for s in atlas.special if s["kind"] == "generalized Hopf"]
    assert len(gh) == 1 and gh[0]["V"] == pytest.approx(13.247, abs=0.01)
    assert gh[0]["Fz"] == pytest.approx(35453.0, rel=2e-3)
    (piece,) = atlas.hopf_curves
    sub = [g for g in piece["segments"] if g["criticality"] == "subcritical"]
    assert len(sub) == 1 and max(sub[0]["V"]) == pytest.approx(13.25, abs=0.1)  # ends at the GH
    assert min(sub[0]["Fz"]) == pytest.approx(35.45e3, rel=0.02)
    i, j = int(np.argmin(abs(atlas.v - 11.2))), 1
    assert atlas.labels()[i, j] == "bistable"
    seen, runs = check_point(m, atlas, i, j)
    assert seen == "bistable", [r.text() for r in runs]
    assert "Hopf curve (torsional): 1 piece(s)" in atlas.summary()


@pytest.mark.slow
def test_klambda3_atlas_of_the_window_and_its_verification(compiled):
    """The `--slices 4` atlas of Figs. 12-14's window with k_lambda = 3: both pieces of the
    torsional curve (the piece V 10.86-31.84 m/s dips below the window and comes back), the
    GH point, bistability at (11.21 m/s, 73.3 kN), where --verify's runs agree.

    --verify samples a second bistable point, (7.864 m/s, 136.7 kN), and its runs disagree:
    all four starts decay to the equilibrium. The label is right there: the stable cycle is
    the large torsional one (psi 1.44 rad, delta 0.115 rad, 10.2 Hz) of the branch from the
    settled run at V = 10.71 m/s, stable for V 7.795..7.958 m/s; a time integration at the
    grid point started on that branch's cycle of V = 7.795 m/s settles on it (psi 1.4377
    rad, delta 0.1144 rad after 120 s); its basin lies beyond the starts' |psi0| <= 0.95 rad
    (psi0 = +-0.99 rad decays too). So the verification reports exactly that point as a
    disagreement of a right label, which this test pins.

    At (100 m/s, 73.3 kN), the window's edge, every start settles on a torsional cycle of
    psi 0.486 rad; the branch from the probe at 76.25 m/s holds it up to the edge, where
    its last point lies at 99.99999999999999 m/s: the atlas called the point `no stable
    state found` until a branch point covered the velocities within rounding of it.

    At (29.82 m/s, 200 kN) every start settles on a torsional cycle of psi 1.40 rad, where
    the atlas said `no stable state found` while the branch step across the branch point
    of cycles below it counted as not stable; the step is now bisected."""
    from nlgshimmy.analysis.bifurcation.settled_runs import check_point
    from nlgshimmy.model.parameters import load_parameter_set

    m = compiled("nonlinear5")
    p = m.param_vector(load_parameter_set("seed-table1-klambda3"))
    atlas = stability_atlas(m, p, n_slices=4, verify=2)
    pieces = [c for c in atlas.hopf_curves if c["mode"] == "torsional"]
    assert len(pieces) == 2
    assert any(np.min(c["V"]) == pytest.approx(10.86, abs=0.02) for c in pieces)
    gh = [s for s in atlas.special if s["kind"] == "generalized Hopf"]
    assert len(gh) == 1 and gh[0]["V"] == pytest.approx(13.247, abs=0.01)
    i = int(np.argmin(abs(atlas.v - 11.21)))
    assert atlas.labels()[i, 1] == "bistable"
    assert check_point(m, atlas, i, 1)[0] == "bistable"
    assert atlas.verification["by_region"]["bistable"] == [2, 1]
    assert atlas.labels()[-1, 1] == "torsional shimmy"
    assert check_point(m, atlas, len(atlas.v) - 1, 1)[0] == "torsional shimmy"
    k = int(np.argmin(abs(atlas.v - 29.82)))
    assert atlas.labels()[k, 3] == "torsional shimmy"
    assert check_point(m, atlas, k, 3)[0] == "torsional shimmy"
    out = [d for d in atlas.verification["disagree"] if d["label"] == "bistable"]
    assert len(out) == 1 and out[0]["observed"] == "stable"
    assert out[0]["V"] == pytest.approx(7.864, abs=0.01)
    assert out[0]["Fz"] == pytest.approx(136.667e3, rel=1e-4)
