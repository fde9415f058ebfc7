"""Where map chunks run: in process, on local processes, or on a dask.distributed cluster.

Every backend runs ``task(manifest_path, chunk_id, P, sim, met)`` for each chunk and yields
``(chunk_id, result)`` as chunks finish. Workers load the compiled model by its manifest path
once per process (:func:`worker_model`), so nothing but a path crosses process boundaries.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator

_MODELS: dict = {}


class SchedulerError(RuntimeError):
    """A dask scheduler could not be reached."""


def worker_model(manifest_path: str):
    """The CompiledModel of ``manifest_path``, loaded once per process."""
    if manifest_path not in _MODELS:
        from ..compiled import CompiledModel

        _MODELS[manifest_path] = CompiledModel.from_manifest(manifest_path)
    return _MODELS[manifest_path]


def _init_worker(manifest_path: str) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    worker_model(manifest_path)


class SerialBackend:
    """Chunks one after the other in this process (workers = 1)."""

    name = "serial"

    def run(self, task: Callable, manifest: str, chunks: Iterable[tuple]) -> Iterator[tuple]:
        for chunk_id, *args in chunks:
            yield chunk_id, task(manifest, chunk_id, *args)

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
                                   initargs=(manifest,))
        futures = {pool.submit(task, manifest, cid, *args): cid for cid, *args in chunks}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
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
        from dask.distributed import Client

        self.address = address
        try:
            # not the process-wide default client: a failed or finished map must not leave one
            # behind (xarray would then take dask locks through it when writing NetCDF)
            if address:
                self.client = Client(address, timeout=timeout, set_as_default=False)
            else:
                self.client = Client(processes=True, n_workers=workers, threads_per_worker=1,
                                     dashboard_address=None, set_as_default=False)
        except ValueError as exc:  # a malformed address: no port, unknown scheme, ...
            raise SchedulerError(f"--scheduler {address!r} is not a dask scheduler address ({exc}); "
                                 f"expected e.g. tcp://host:8786, or omit --scheduler to run on local "
                                 f"processes") from None
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"cannot reach the dask scheduler at {address!r} within {timeout:g} s "
                                 f"({type(exc).__name__}: {exc}); start one with `dask scheduler` "
                                 f"or omit --scheduler to run on local processes") from None

    def run(self, task: Callable, manifest: str, chunks: Iterable[tuple]) -> Iterator[tuple]:
        from dask.distributed import as_completed

        futures = {}
        for cid, *args in chunks:
            fut = self.client.submit(task, manifest, cid, *args, pure=False)
            futures[fut] = cid
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                yield futures[fut], fut.result()
        except BaseException:
            self.client.cancel(list(futures))
            raise

    def close(self) -> None:
        self.client.close()


def make_backend(workers: int = 1, scheduler: str | None = None, dask_local: bool = False,
                 timeout: float = 10.0):
    """Serial (workers 1), process pool (workers > 1), or dask (scheduler / dask_local)."""
    if workers < 1:
        raise ValueError(f"workers = {workers} must be >= 1")
    if scheduler or dask_local:
        return DaskBackend(scheduler, workers, timeout)
    return SerialBackend() if workers == 1 else ProcessBackend(workers)
