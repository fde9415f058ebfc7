"""Map faults: threaded dask workers, failed points, foreign / corrupt chunks, the folder lock,
a map without workers, and SIGTERM / SIGKILL of a running map (no process left behind)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from nlgshimmy.analysis.nonlinear import maps, sweep_backends
from nlgshimmy.analysis.nonlinear.file_attrs import without_history
from nlgshimmy.analysis.nonlinear.folder_lock import FolderBusy, FolderLock
from nlgshimmy.analysis.nonlinear.history import STATUSES
from nlgshimmy.analysis.nonlinear.maps import MapError, plan_map, run_map
from nlgshimmy.analysis.nonlinear.simulate import SimulationOptions
from nlgshimmy.cli import main

SHORT = SimulationOptions(t_end=4.0, window=1.0)
V = np.linspace(10.0, 90.0, 4)
FZ = np.linspace(2e4, 2e5, 3)
FAILED = STATUSES.index("failed")


@pytest.fixture(scope="module")
def plan(compiled):
    return plan_map(compiled("nonlinear5"), V, FZ, sim=SHORT)


@pytest.fixture(scope="module")
def reference(plan):
    return run_map(plan, None, progress=False, chunk_size=2).dataset


def test_a_threaded_dask_worker_gives_the_serial_map(plan, reference):
    from dask.distributed import LocalCluster

    # one worker process with 2 threads (the default of `dask worker`): models and integrators
    # must be per thread; chunks of 1 point keep both threads busy at once
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as cluster:
        result = run_map(plan, None, scheduler=cluster.scheduler_address, progress=False, chunk_size=1)
    assert result.n_failed == 0
    xr.testing.assert_identical(without_history(result.dataset), without_history(reference))


def test_models_are_per_thread():
    manifest = maps.manifest_path(__import__("nlgshimmy").load("nonlinear5"))
    here = sweep_backends.worker_model(manifest)
    assert sweep_backends.worker_model(manifest) is here
    other = []
    t = threading.Thread(target=lambda: other.append(sweep_backends.worker_model(manifest)))
    t.start()
    t.join()
    assert other[0] is not here and other[0].hash == here.hash


def _failing_first(real, bad_points: set, calls: list):
    """compute_chunk that raises for chunks holding ``bad_points`` (once) and counts points."""

    def task(manifest, cid, P, sim, met):
        calls.extend(P[:, 0].tolist())
        if bad_points and any(int(i) in bad_points for i in _indices(P)):
            bad_points.clear()
            raise RuntimeError("worker trouble")
        return real(manifest, cid, P, sim, met)

    return task


def _indices(P):
    """Flat point indices (C order over V, Fz) of the parameter rows P, looked up by value."""
    m = __import__("nlgshimmy").load("nonlinear5")
    iv = np.searchsorted(V, P[:, m.param_names.index("V")])
    jf = np.searchsorted(FZ, P[:, m.param_names.index("Fz")])
    return iv * FZ.size + jf


def test_a_failed_point_is_retried_on_resume(tmp_path, plan, reference, monkeypatch):
    calls: list = []
    monkeypatch.setattr(maps, "compute_chunk", _failing_first(maps.compute_chunk, {5}, calls))
    first = run_map(plan, tmp_path, progress=False, chunk_size=2)
    assert first.n_failed == 2 and len(first.failures) == 1  # the chunk of points 4, 5
    assert first.failures[0] == ("2 points (V, Fz) = (36.6667, 110000), (36.6667, 200000): "
                                 "RuntimeError: worker trouble")
    status = first.dataset["status"].values.ravel()
    assert list(np.flatnonzero(status == FAILED)) == [4, 5]
    n_first = len(calls)
    second = run_map(plan, tmp_path, progress=False, chunk_size=2)
    assert len(calls) - n_first == 2 and second.n_computed == 2  # only the failed points
    xr.testing.assert_identical(without_history(second.dataset), without_history(reference))


def test_a_point_saved_as_failed_is_recomputed(tmp_path, plan, reference, monkeypatch):
    real = maps.compute_chunk

    def fail_status(manifest, cid, P, sim, met):
        out = real(manifest, cid, P, sim, met)
        out["status"][:] = FAILED  # e.g. a CVODES failure inside the limits
        return out

    monkeypatch.setattr(maps, "compute_chunk", fail_status)
    assert run_map(plan, tmp_path, progress=False, chunk_size=4).n_failed == plan.n_points
    monkeypatch.setattr(maps, "compute_chunk", real)
    again = run_map(plan, tmp_path, progress=False, chunk_size=4)
    assert again.n_computed == plan.n_points and again.n_failed == 0
    xr.testing.assert_identical(without_history(again.dataset), without_history(reference))


def test_map_command_exits_1_with_a_summary_when_points_failed(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(maps, "compute_chunk", _failing_first(maps.compute_chunk, {0}, []))
    argv = ["map", "--model", "nonlinear5", "--v-range", "10:90:4", "--fz-range", "2e4:2e5:3",
            "--t-end", "4", "--window", "1", "--workers", "1", "--chunk-size", "2", "--no-progress",
            "--no-plot", "--out", str(tmp_path)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "2 of 12 points failed" in err and "RuntimeError: worker trouble" in err and "retry" in err
    assert main(argv) == 0  # the rerun retries them
    assert "2 computed and 10 resumed" in capsys.readouterr().out


def test_a_chunk_of_other_settings_is_refused_without_spec_json(tmp_path, compiled):
    m = compiled("nonlinear5")
    run_map(plan_map(m, [20.0], [5e4], overrides={"k_psi": 1e5}, sim=SHORT), tmp_path, progress=False)
    (tmp_path / "partial" / "spec.json").unlink()
    with pytest.raises(MapError, match=r"chunk .*chunk-00000000-\w+\.npz was computed with other settings "
                                       r"\(changed: parameters \(k_psi: 100000 -> 380000\)\)"):
        run_map(plan_map(m, [20.0], [5e4], sim=SHORT), tmp_path, progress=False)


def test_the_resume_refusal_names_the_changed_parameters(tmp_path, compiled):
    m = compiled("nonlinear5")
    run_map(plan_map(m, [20.0], [5e4], sim=SHORT), tmp_path, progress=False)
    changed = r"changed: parameters \(c_psi: [\d.]+ -> 7, k_psi: 380000 -> 200000\)"
    with pytest.raises(MapError, match=changed):
        run_map(plan_map(m, [20.0], [5e4], overrides={"k_psi": 2e5, "c_psi": 7.0}, sim=SHORT), tmp_path,
                progress=False)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_a_corrupt_chunk_is_named_and_recomputed(tmp_path, plan, reference, capsys, damage):
    run_map(plan, tmp_path, progress=False, chunk_size=3)
    chunk = sorted((tmp_path / "partial").glob("chunk-*.npz"))[1]
    data = chunk.read_bytes()
    chunk.write_bytes({"truncate": data[: len(data) // 2], "garbage": b"not a zip file",
                       "empty": b""}[damage])
    again = run_map(plan, tmp_path, progress=False, chunk_size=3)
    err = capsys.readouterr().err
    assert f"{chunk} cannot be read" in err and "recomputed" in err
    assert again.n_computed == 3 and (chunk.parent / (chunk.name + ".corrupt")).exists()
    xr.testing.assert_identical(without_history(again.dataset), without_history(reference))


def test_a_second_run_on_a_locked_folder_is_refused_naming_the_holder(tmp_path, plan, capsys):
    with FolderLock(tmp_path):
        with pytest.raises(FolderBusy, match=rf"in use by another run \(pid {os.getpid()} on host "):
            run_map(plan, tmp_path, progress=False)
        rc = main(["map", "--model", "nonlinear5", "--v-range", "10:20:2", "--fz-range", "2e4:3e4:2",
                   "--no-progress", "--out", str(tmp_path)])
        assert rc == 2 and f"pid {os.getpid()}" in capsys.readouterr().err
    assert not (tmp_path / "partial").exists()  # refused before anything was computed
    run_map(plan_map(plan.model, [20.0], [5e4], sim=SHORT), tmp_path, progress=False)  # released


def test_the_lock_of_a_killed_run_does_not_block(tmp_path):
    code = ("import os, sys; from nlgshimmy.analysis.nonlinear.folder_lock import FolderLock; "
            "FolderLock(sys.argv[1]).__enter__(); print('locked', flush=True); os.kill(os.getpid(), 9)")
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == -9 and "locked" in res.stdout
    with FolderLock(tmp_path):  # the kernel dropped the killed process's lock
        pass


def test_a_map_without_workers_says_it_is_waiting(plan, reference, capsys, monkeypatch):
    from dask.distributed import LocalCluster

    monkeypatch.setattr(sweep_backends, "WAIT_REPORT_INTERVAL", 0.5)
    with LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster:
        box: list = []
        t = threading.Thread(target=lambda: box.append(
            run_map(plan, None, scheduler=cluster.scheduler_address, progress=False, chunk_size=6)))
        t.start()
        deadline = time.monotonic() + 30
        while "waiting: no dask worker" not in capsys.readouterr().err:
            assert time.monotonic() < deadline and t.is_alive(), "no waiting message"
            time.sleep(0.3)
        cluster.scale(1)  # a worker arrives: the map finishes
        t.join(timeout=120)
    assert box and box[0].n_failed == 0
    xr.testing.assert_identical(without_history(box[0].dataset), without_history(reference))


# --- signals: no process left behind ---------------------------------------------------------
def _stat(stat: Path) -> tuple[str, int] | None:
    """(state, parent pid) of a /proc/<pid>/stat file, None if the process is gone."""
    try:
        fields = stat.read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        st = _stat(stat)
        if st and st[0] != "Z":
            parents[int(stat.parent.name)] = st[1]
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        out.update(kids)
        todo.extend(kids)
    return out


def _alive(pids: set[int]) -> set[int]:
    return {p for p in pids if (st := _stat(Path(f"/proc/{p}/stat"))) and st[0] != "Z"}


def _map_argv(out: Path, *more: str) -> list[str]:
    """A map that outlasts its first chunk by several seconds (400 points in chunks of 2): with
    its runs in SIMD lanes a 100-point map could finish before the test's signal landed."""
    return [sys.executable, "-m", "nlgshimmy", "map", "--model", "nonlinear5", "--v-range", "10:90:20",
            "--fz-range", "2e4:2e5:20", "--workers", "2", "--chunk-size", "2", "--no-progress", "--no-plot",
            "--out", str(out), *more]


def _start_map(out: Path, *more: str, session: bool = False, env: dict | None = None) -> subprocess.Popen:
    """The map command in a subprocess; output to files (orphans would hold pipes open). With
    ``session`` it leads a process group of its own, as a job in a terminal does."""
    log = out.parent / f"{out.name}.log"
    with open(log, "w") as fh:
        # SIGINT as in a terminal: a test run started in the background of a non-interactive
        # shell (`cmd &`) inherits SIGINT ignored, and Python then never raises KeyboardInterrupt
        return subprocess.Popen(_map_argv(out, *more), stdout=fh, stderr=subprocess.STDOUT,
                                start_new_session=session, env=env,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for_chunk(proc: subprocess.Popen, out: Path) -> set[int]:
    deadline = time.monotonic() + 180
    while not list((out / "partial").glob("chunk-*.npz")):
        assert proc.poll() is None, (out.parent / f"{out.name}.log").read_text()
        assert time.monotonic() < deadline, "no chunk finished in time"
        time.sleep(0.2)
    kids = _children(proc.pid)
    assert len(kids) >= 2  # the pool's two workers (and the resource tracker)
    return kids


def _gone_within(pids: set[int], seconds: float) -> set[int]:
    deadline = time.monotonic() + seconds
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = _alive(pids)
    for p in left:  # never leave them to the rest of the test run
        os.kill(p, signal.SIGKILL)
    return left


def _signal_map(out: Path, sig: int) -> tuple[subprocess.Popen, set[int]]:
    """Start a map, send ``sig`` once a chunk is finished; (the process, its children still
    alive 20 s later: killed, so none outlives the test)."""
    proc = _start_map(out)
    kids: set[int] = set()
    try:
        kids = _wait_for_chunk(proc, out)
        proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        proc.kill()
        left = _gone_within(kids, 20)
    return proc, left


def test_sigterm_keeps_finished_chunks_and_leaves_no_process(tmp_path):
    proc, left = _signal_map(tmp_path, signal.SIGTERM)
    err = (tmp_path.parent / f"{tmp_path.name}.log").read_text()
    assert proc.returncode == 143 and "finished points are kept" in err, err
    assert "Traceback" not in err and "leaked" not in err, err
    assert not left, "processes left behind after SIGTERM"
    kept = list((tmp_path / "partial").glob("chunk-*.npz"))
    assert kept and not (tmp_path / "map.nc").exists()
    for f in kept:  # finished chunks are whole and carry the map's settings
        with np.load(f) as z:
            assert json.loads(str(z["fingerprint"]))["model"] == "nonlinear5"


def test_ctrl_c_while_the_workers_start_leaves_no_traceback_nor_process(tmp_path):
    """A Ctrl-C that lands while the pool's workers are still starting (slow imports on a
    loaded machine; here a sitecustomize that sleeps in every spawned process) stops the map
    like any other, without a KeyboardInterrupt traceback from a starting worker."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import sys, time\nif any('spawn_main' in a for a in sys.argv):\n    time.sleep(6)\n")
    path = [str(site), *filter(None, [os.environ.get("PYTHONPATH")])]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(path))
    out = tmp_path / "m"
    proc = _start_map(out, session=True, env=env)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while len(kids := {k for k in _children(proc.pid)
                           if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()}) < 2:
            assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "m.log").read_text()
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # the workers sleep in their start
        proc.wait(timeout=60)
    finally:
        proc.kill()
        left = _gone_within(kids, 20)
    err = (tmp_path / "m.log").read_text()
    assert proc.returncode == 130 and "interrupted" in err, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert not left, "processes left behind after Ctrl-C"


@pytest.mark.parametrize("backend", [[], ["--dask"]], ids=["processes", "dask"])
def test_ctrl_c_leaves_no_semaphore_nor_traceback_and_the_map_resumes(tmp_path, backend):
    """Ctrl-C in a terminal signals the whole process group, workers included: the map says
    where its finished points are, its stopped workers leave no named semaphore behind (the
    resource tracker's "leaked semaphore objects" warning), and the same command finishes it."""
    out = tmp_path / "m"
    proc = _start_map(out, *backend, session=True)
    kids: set[int] = set()
    try:
        kids = _wait_for_chunk(proc, out)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        proc.kill()
        left = _gone_within(kids, 20)  # the resource tracker warns as it exits
    err = (tmp_path / "m.log").read_text()
    assert proc.returncode == 130 and "finished points are kept" in err, err
    assert "leaked" not in err and "Traceback" not in err, err
    assert not left, "processes left behind after Ctrl-C"
    again = subprocess.run(_map_argv(out, *backend), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "resumed from" in again.stdout, again.stdout + again.stderr
    assert "leaked" not in again.stderr, again.stderr
    assert (out / "map.nc").exists()


def test_an_interrupt_inside_casadi_stops_a_serial_run_instead_of_failing_its_chunk():
    """Ctrl-C inside a CasADi call (the atlas's slices) surfaced as ``SystemError: <function
    DM.__array__> returned a result with an exception set``: the serial backend counted the
    chunk as failed and the run went on to write its results with exit 0."""
    from nlgshimmy.cli import Terminated

    calls = []

    def task(manifest, cid, stop):
        calls.append(cid)
        try:
            raise stop
        except KeyboardInterrupt as exc:
            raise SystemError("<function DM.__array__> returned a result with an exception set") from exc

    for stop in (KeyboardInterrupt(), Terminated("signal 15")):  # the exit code stays 130 / 143
        calls.clear()
        with pytest.raises(KeyboardInterrupt) as caught:
            list(sweep_backends.SerialBackend().run(task, "m", [(0, stop), (1, stop)]))
        assert caught.value is stop and calls == [0]
    (cid, outcome), = sweep_backends.SerialBackend().run(lambda m, c: 1 / 0, "m", [(0,)])
    assert isinstance(outcome, sweep_backends.ChunkFailure)  # other errors still fail the chunk


def test_sigkill_of_the_map_takes_its_workers_down(tmp_path):
    proc, left = _signal_map(tmp_path, signal.SIGKILL)
    assert proc.returncode == -9
    assert not left, "pool workers outlived their killed parent"
