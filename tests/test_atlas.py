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
    atlas = stability_atlas(m, p, (8.0, 40.0), (8e4, 1e5), n_slices=2, n_v=40)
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
])
def test_cli_bad_input_is_a_clear_error(tmp_path, capsys, argv, match):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert match in capsys.readouterr().err


def test_cli_cycles_without_a_cycle_exits_1(tmp_path, capsys):
    """A settled run at a stable point has no cycle to start from: exit 1 with the reason."""
    assert main(["cycles", "--model", "nonlinear5", "--start", "simulation", "--at", "20",
                 "--set", "Fz=2e4", "--out", str(tmp_path)]) == 1
    assert "settled to the equilibrium" in capsys.readouterr().err
