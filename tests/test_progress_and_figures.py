"""What a user sees while and after ``reproduce`` runs: named stages with an estimate, what is
compiled, the Fig. 5 command and the captions of Figs. 9-10 (the stage and map names of a real
``reproduce`` run: tests/test_maps.py)."""

from __future__ import annotations

import io
import logging

import numpy as np

from nlgshimmy.analysis.figures.linear_charts import boundary_family, curve_ends_text
from nlgshimmy.analysis.stage_progress import StageProgress
from nlgshimmy.cli import main


def test_stage_progress_names_stages_and_estimates_time_left():
    out = io.StringIO()
    prog = StageProgress({"first": 1.0, "second": 3.0}, bar=False, stream=out)
    with prog.stage("first"):
        prog.advance(0.5)
        assert prog.done == 0.5
        prog.advance(10.0)  # never more than the stage's own weight
        assert prog.done == 1.0
    with prog.stage("second"):
        pass
    prog.close()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("[1/2] first (elapsed 0:00)")
    assert lines[1].startswith("[2/2] second (elapsed") and "left (estimate)" in lines[1]
    assert lines[2].startswith("done in") and prog.done == 4.0


def test_an_interrupted_reproduce_says_stopped_and_how_to_resume(tmp_path, monkeypatch, capsys):
    """Not 'done in' before 'interrupted'; the maps' finished points are named for a rerun."""
    from nlgshimmy.analysis import reproduce

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(reproduce, "_fig_external", interrupted)
    monkeypatch.setattr(reproduce, "MODELS", ())  # nothing to build
    assert main(["reproduce", "--quick", "--no-progress", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert "done in" not in err and "stopped after 0:0" in err, err
    assert f"finished map points are kept in {tmp_path / 'maps'}" in err and "again to resume" in err


def test_build_messages_say_what_is_compiled(tmp_path, monkeypatch):
    from nlgshimmy.codegen.build import ensure_built
    from nlgshimmy.model import get_model

    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    log = logging.getLogger("nlgshimmy")
    log.addHandler(handler)
    level = log.level
    log.setLevel(logging.INFO)  # setLevel, not the attribute: it clears the logger's level cache
    try:
        ensure_built(get_model("linear5"), root=tmp_path)
    finally:
        log.removeHandler(handler)
        log.setLevel(level)
    text = stream.getvalue()
    assert "linear5: not built yet; generating C" in text
    assert "linear5: built linear5_" in text


def test_friction_figure_command(tmp_path, capsys):
    assert main(["friction-figure", "--source", "eq19", "--sigmas", "0,0.5", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig05_coulomb_torque.png").stat().st_size > 0
    assert main(["friction-figure", "--sigmas", "-1", "--out", str(tmp_path)]) == 2
    assert "--sigmas" in capsys.readouterr().err


def test_figs_9_10_caption_says_where_curves_stop(compiled):
    """c_psi x 1.5 has no crossing below 200 kN at high V (stable there) and none at V = 2 m/s:
    the caption names both ends with their status."""
    m = compiled("linear5")
    p = m.param_vector()
    i = m.param_names.index("c_psi")
    V = np.array([2.0, 20.0, 60.0, 96.0, 100.0])
    fam = boundary_family(m, "c_psi", [p[i], 1.5 * p[i]], V, p=p)
    crit = [r.critical() for r in fam.results]
    text = curve_ends_text(fam)
    assert np.isnan(crit[1][[0, -2, -1]]).all() and np.isfinite(crit[1][1:3]).all()
    assert f"c_psi = {1.5 * p[i]:.4g}: stable in range at V = 2, 96-100 m/s" in text
