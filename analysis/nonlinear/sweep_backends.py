"""Where map chunks run: in process, on local processes, or on a dask.distributed cluster.

Every backend runs ``task(manifest_path, chunk_id, P, sim, met)`` for each chunk and yields
``(chunk_id, outcome)`` as chunks finish: the task's result, or a :class:`ChunkFailure` when
the task raised or its worker died (the map then counts those points as failed and retries
them on resume). Workers load the compiled model by its manifest path once per thread
(:func:`worker_model`: a CompiledModel calls through preallocated buffers and is not
thread-safe, and a dask worker runs several threads), so nothing but a path crosses process
boundaries. Local pool workers die with the map process (Linux: ``PR_SET_PDEATHSIG``), also
when it is killed with SIGKILL.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

_LOCAL = threading.local()  # per-thread: manifest path -> CompiledModel

#: seconds between the "waiting: no dask worker" messages while no worker is connected
WAIT_REPORT_INTERVAL = 30.0


class SchedulerError(RuntimeError):
    """A dask scheduler could not be reached."""


@dataclass(frozen=True)
class ChunkFailure:
    """A chunk whose task raised, or whose worker died: ``message`` says which and why."""

    message: str


def worker_model(manifest_path: str):
    """The CompiledModel of ``manifest_path``, loaded once per thread (one per dask worker
    thread: the model's preallocated call buffers must not be shared between threads)."""
    models = getattr(_LOCAL, "models", None)
    if models is None:
        models = _LOCAL.models = {}
    if manifest_path not in models:
        from ..compiled import CompiledModel

        models[manifest_path] = CompiledModel.from_manifest(manifest_path)
    return models[manifest_path]


def die_with_parent(parent_pid: int) -> None:
    """Ask the kernel to SIGTERM this process when its parent dies (Linux prctl
    PR_SET_PDEATHSIG; elsewhere a no-op), and exit at once if the parent is already gone."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            return
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def no_named_semaphores() -> None:
    """Give tqdm a thread lock in this worker process instead of the multiprocessing RLock it
    creates with its first bar (a disabled one too). A spawned process registers such a lock's
    named semaphore with multiprocessing's resource tracker and unlinks it in an exit finalizer,
    which a terminated worker never runs: every worker stopped on an interrupt then left one
    behind ("resource_tracker: There appear to be N leaked semaphore objects"). Workers draw no
    bars, so they need no lock shared between processes."""
    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())


def _init_worker(manifest_path: str, parent_pid: int | None = None) -> None:
    if parent_pid is not None:
        die_with_parent(parent_pid)
    no_named_semaphores()
    worker_model(manifest_path)
    # what the worker holds from now on (modules, CasADi, the model) is never garbage: the
    # cyclic collector skips it (it scanned those objects again and again while the chunks'
    # results came and went: 3 % of a map's time, perf)
    gc.freeze()


def interrupt_in(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C (KeyboardInterrupt, or the CLI's SIGTERM subclass of it) in the chain of
    causes of ``exc``, None if there is none: CasADi, interrupted inside a call back into
    Python, raises ``SystemError: ... returned a result with an exception set`` from it."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _failure(exc: BaseException) -> ChunkFailure:
    text = str(exc).strip().splitlines()
    return ChunkFailure(f"{type(exc).__name__}: {text[-1] if text else ''}".rstrip(": "))


class SerialBackend:
    """Chunks one after the other in this process (workers = 1)."""

    name = "serial"

    def run(self, task: Callable, manifest: str, chunks: Iterable[tuple]) -> Iterator[tuple]:
        for chunk_id, *args in chunks:
            try:
                outcome = task(manifest, chunk_id, *args)
            except Exception as exc:
                stop = interrupt_in(exc)
                if stop is not None:  # a Ctrl-C, not a failed chunk: stop as at one
                    raise stop from None
                outcome = _failure(exc)
            yield chunk_id, outcome

    def close(self) -> None:
        pass


class ProcessBackend:
    """A ``ProcessPoolExecutor`` of ``workers`` processes, each preloading the model."""

    name = "processes"

    def __init__(self, workers: int):
        self.workers = workers

    def run(self, task: Callable, manifest: str, chunks: Iterable[tuple]) -> Iterator[tuple]:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context("spawn")  # no fork of a process holding CasADi / threads
        pool = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(manifest, os.getpid()))
        futures = {}
        try:
            # the workers start on the first submits; a Ctrl-C meanwhile is raised after them
            with _sigint_deferred_in_children(), single_threaded_libraries_in_children():
                futures = {pool.submit(task, manifest, cid, *args): cid for cid, *args in chunks}
            for fut in as_completed(futures):
                exc = fut.exception()
                yield futures[fut], (fut.result() if exc is None else _failure(exc))
        except BaseException:  # interrupt: drop queued chunks, stop the running ones
            workers = list(pool._processes.values()) if getattr(pool, "_processes", None) else []
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in workers:  # our own pool's workers; their chunks were not saved anyway
                proc.terminate()
            raise
        pool.shutdown(wait=True)

    def close(self) -> None:
        pass


class DaskBackend:
    """dask.distributed: a scheduler at ``address``, or a LocalCluster of ``workers`` processes."""

    name = "dask"

    def __init__(self, address: str | None = None, workers: int = 2, timeout: float = 10.0):
        Client = _quiet_client_class()
        tornado_log = logging.getLogger("tornado.application")
        if not any(isinstance(f, _InterruptedSyncFilter) for f in tornado_log.filters):
            tornado_log.addFilter(_InterruptedSyncFilter())
        self.address = address
        self._interrupted = False
        # not the process-wide default client: a failed or finished map must not leave one
        # behind (xarray would then take dask locks through it when writing NetCDF)
        if not address:
            with _sigint_ignored_in_children(), single_threaded_libraries_in_children():
                self.client = Client(processes=True, n_workers=workers, threads_per_worker=1,
                                     dashboard_address=None, set_as_default=False)
            return
        try:  # the errors below are those of a scheduler address
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except ValueError as exc:  # a malformed address: no port, unknown scheme, ...
            raise SchedulerError(f"--scheduler {address!r} is not a dask scheduler address ({exc}); "
                                 f"expected e.g. tcp://host:8786, or omit --scheduler to run on local "
                                 f"processes") from None
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"cannot reach the dask scheduler at {address!r} within {timeout:g} s "
                                 f"({type(exc).__name__}: {exc}); start one with `dask scheduler` "
                                 f"or omit --scheduler to run on local processes") from None
        except Exception as exc:  # something answered that is not a dask scheduler
            text = str(exc).strip().splitlines()
            raise SchedulerError(f"--scheduler {address!r} did not answer as a dask scheduler "
                                 f"({type(exc).__name__}: {text[-1] if text else ''}); expected e.g. "
                                 f"tcp://host:8786 of a running `dask scheduler`") from None

    def run(self, task: Callable, manifest: str, chunks: Iterable[tuple]) -> Iterator[tuple]:
        from dask.distributed import as_completed

        futures = {}
        for cid, *args in chunks:
            fut = self.client.submit(task, manifest, cid, *args, pure=False)
            futures[fut] = cid
        pending = set(futures)
        stop = threading.Event()
        watch = threading.Thread(target=self._report_waiting, args=(pending, stop), daemon=True)
        watch.start()
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                pending.discard(fut)
                if fut.status == "finished":
                    yield futures[fut], fut.result()
                else:  # "error" (raised, or the worker died: KilledWorker) or "cancelled"
                    exc = fut.exception() if fut.status == "error" else None
                    yield futures[fut], (_failure(exc) if exc is not None
                                         else ChunkFailure(f"task {fut.status}"))
        except BaseException:
            if not self.address:  # our own cluster: its workers' logs of being stopped are no news
                self._interrupted = True
                with contextlib.suppress(Exception):
                    self.client.run(_quiet_worker_logs)
            self.client.cancel(list(futures))
            raise
        finally:
            stop.set()

    def _report_waiting(self, pending: set, stop: threading.Event) -> None:
        """Say on stderr, every WAIT_REPORT_INTERVAL s, that the map is waiting while the
        scheduler has no worker (instead of hanging silently)."""
        where = f"the scheduler at {self.address}" if self.address else "the local dask cluster"
        last = time.monotonic()
        while not stop.wait(min(1.0, WAIT_REPORT_INTERVAL)):
            if time.monotonic() - last < WAIT_REPORT_INTERVAL:
                continue
            last = time.monotonic()
            try:
                n_workers = len(self.client.scheduler_info().get("workers", {}))
            except Exception:  # scheduler gone: say so
                n_workers = -1
            if n_workers > 0 or stop.is_set():
                continue
            why = "no dask worker is connected to" if n_workers == 0 else "cannot reach"
            print(f"nlgshimmy map: waiting: {why} {where}; {len(pending)} chunk(s) pending "
                  f"(start a worker with `dask worker {self.address or 'ADDRESS'}`, or press Ctrl-C: "
                  f"finished chunks are kept)", file=sys.stderr, flush=True)

    def close(self) -> None:
        if not self._interrupted:
            self.client.close()
            return
        # our own cluster after an interrupt: its scheduler, in this process, logs the workers'
        # removal ("lost already computed tasks") and, when the client's comm closed first, a
        # CRITICAL record with a CommClosedError traceback; none of it is news to the user,
        # who was told where the finished points are. The level is restored afterwards.
        log = logging.getLogger("distributed")
        level = log.level
        log.setLevel(logging.CRITICAL + 1)
        try:
            self.client.close()
        finally:
            log.setLevel(level)


class _InterruptedSyncFilter:
    """Drops one known log record of distributed: a Ctrl-C during a blocking client call
    (``distributed.utils.sync``) schedules its ``cancel`` callback, which fails with
    "NameError: cannot access free variable 'future'" on the event loop and is logged by
    tornado as an error with a traceback; the interrupt itself is handled (the map stops and
    says where its points are). Every other record passes."""

    def filter(self, record) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not (isinstance(exc, NameError) and "free variable 'future'" in str(exc)
                    and "sync.<locals>.cancel" in record.getMessage())


def _quiet_worker_logs() -> None:
    """In a local cluster's worker stopped by an interrupt: no log lines below CRITICAL (the
    cancelled tasks' CancelledError warnings and the heartbeat errors of a worker that outlives
    its scheduler by a moment while its running task ends)."""
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


#: thread counts of the numerical libraries a worker loads (OpenBLAS, OpenMP): read when the
#: library loads, i.e. from the environment the worker process starts with
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def single_threaded_libraries_in_children():
    """Worker processes started inside this block get one thread per numerical library
    (unless the user's environment sets a count): a map already runs one worker per core, and
    each worker's OpenBLAS thread spinning after a call took CPU from the other worker. Set
    in the parent, since a spawned worker imports numpy before any initializer runs; the
    parent's own environment is restored afterwards."""
    added = [k for k in THREAD_VARIABLES if k not in os.environ]
    for k in added:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


@contextlib.contextmanager
def _sigint_deferred_in_children():
    """SIGINT blocked while the process pool's workers start: they inherit the signal mask
    (spawned: across exec too) and never receive SIGINT, so Ctrl-C, which signals the whole
    process group, reaches only the map process, which cancels the tasks and stops the workers
    (instead of a KeyboardInterrupt traceback from a worker still importing on a loaded
    machine). A Ctrl-C during the block stays pending and is raised here when it ends. Not in
    a thread other than the main one (no signals there); SIG_IGN where signal masks are not
    available (a Ctrl-C during the block is then lost)."""
    if not hasattr(signal, "pthread_sigmask"):
        with _sigint_ignored_in_children():
            yield
        return
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def _sigint_ignored_in_children():
    """SIGINT ignored while the local cluster's processes start: they inherit that (spawned or
    forked), so Ctrl-C, which signals the whole process group, reaches only the map process,
    which cancels the tasks and closes the cluster (instead of a KeyboardInterrupt traceback
    from every worker process). A Ctrl-C during the cluster's start (seconds) is ignored too
    (deferred, as for the pool, it would be raised in the middle of the client's set-up).
    Not in a thread other than the main one (no signals there)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _quiet_client_class():
    """dask's Client, except that a client whose connection failed in its constructor is
    closed quietly when collected (dask's own __del__ prints "Exception ignored ...
    TimeoutError" at exit after the error was already reported)."""
    from dask.distributed import Client

    class QuietClient(Client):
        def __del__(self):
            with contextlib.suppress(Exception):
                if self.status not in ("closed", "newly-created"):
                    self.close(timeout=1)

    return QuietClient


def make_backend(workers: int = 1, scheduler: str | None = None, dask_local: bool = False,
                 timeout: float = 10.0):
    """Serial (workers 1), process pool (workers > 1), or dask (scheduler / dask_local)."""
    if workers < 1:
        raise ValueError(f"workers = {workers} must be >= 1")
    if scheduler or dask_local:
        return DaskBackend(scheduler, workers, timeout)
    return SerialBackend() if workers == 1 else ProcessBackend(workers)
