"""Where a sweep's batches run, and what of a study is already on disk.

A sweep (``rths compare``) is a list of independent batches. :func:`run_batches` runs them
in this process (one process), in a local process pool (today's default), or on a Dask
cluster (``dask.distributed``): ``scheduler: local`` starts a local one with ``processes``
workers, an address (``tcp://host:8786``) uses a running one, whose workers must have this
workspace installed (``source env.sh`` before ``dask worker``). A batch's function gets
everything it needs in its arguments and returns data, so a worker needs no file of the
client's. The results are the same whichever runs them: each batch is computed the same
way, and the caller orders them.

:class:`BatchStore` keeps each finished batch as a JSON file as soon as it completes, so an
interrupted or extended study runs only the runs it does not find there: a run is found by
its :func:`fingerprint`, a digest of everything that makes it (run configuration,
compensator parameters, plant, and the code that computes it: :func:`code_version`), so a
run of changed settings, or one computed by other code, is never taken for an old one.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

from rths_msgs_py.compiled import SOURCES

#: more tries of a batch on a Dask cluster after its worker died under it or it raised
RETRIES = 2
#: a worker's environment: a batch is small-array numpy, where a BLAS thread pool per worker
#: only fights the other workers for the cores (2 workers ran 4.9x slower with OpenBLAS's
#: default pools than with one thread each, here)
WORKER_ENVIRONMENT = {'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1',
                      'MKL_NUM_THREADS': '1'}


@contextlib.contextmanager
def _worker_environment():
    """:data:`WORKER_ENVIRONMENT` for the processes started in the block (the workers read
    it when they load numpy: they are spawned, not forked from a process that has)."""
    saved = {k: os.environ.get(k) for k in WORKER_ENVIRONMENT}
    os.environ.update(WORKER_ENVIRONMENT)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


class SweepError(RuntimeError):
    """A batch failed; the message names it and what it raised."""


def code_version() -> str:
    """A digest of the Python sources of every package that computes a run or an
    identification, as installed (the kernels' cache is named by the same digest): a study
    resumed after the code changed runs again rather than mix numbers of two versions."""
    return SOURCES


def fingerprint(*parts: object) -> str:
    """A digest of ``parts`` (JSON-serializable: configuration values, parameters, seeds)
    and of :func:`code_version`."""
    text = json.dumps([code_version(), *parts], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class BatchStore:
    """A study's finished runs: ``<folder>/<batch name>.json`` each holding a list of run
    dicts with their ``fingerprint``. Written whole or not at all (a temporary file renamed),
    so an interrupted study leaves no half batch."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def runs(self) -> dict[str, dict]:
        """Every run on disk, by fingerprint (a batch file that cannot be read is named and
        left out: its runs are run again)."""
        found: dict[str, dict] = {}
        for path in sorted(self.folder.glob('*.json')):
            try:
                batch = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                print(f'[sweep] WARNING: {path} cannot be read ({exc}); its runs are run again',
                      file=sys.stderr, flush=True)
                continue
            for run in batch:
                found[run['fingerprint']] = run
        return found

    def write(self, name: str, runs: Sequence[dict]) -> Path:
        path = self.folder / f'{name}.json'
        partial = path.with_suffix('.json.part')
        partial.write_text(json.dumps(list(runs), default=str))
        os.replace(partial, path)
        return path


def _dask_client(scheduler: str, workers: int):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - dask is in requirements.txt
        raise SweepError('scheduler is set but dask.distributed is not installed '
                         '(pip install "distributed")') from None
    if scheduler == 'local':
        with _worker_environment():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout='30s'), None
    except (OSError, TimeoutError) as exc:
        raise SweepError(f'scheduler {scheduler!r}: cannot connect ({exc})') from None


def run_batches(function: Callable[[object], list[dict]], jobs: Sequence[object],
                names: Sequence[str], on_done: Callable[[int, list[dict]], None],
                processes: int = 1, scheduler: str | None = None,
                log: Callable[[str], None] = print, costs: Sequence[float] | None = None,
                kind: str = 'batch') -> None:
    """Run ``function(job)`` for every job; call ``on_done(i, result)`` in this process as
    each completes (in completion order), with a line of progress (``kind`` names a job; the
    time to go is from ``costs``, each job's expected work, if given, else from the count).
    ``scheduler``: None (this process if ``processes`` is 1, else a process pool), ``local``
    or a Dask address."""
    if not jobs:
        return
    t0, done, done_cost = time.monotonic(), 0, 0.0
    costs = [1.0] * len(jobs) if costs is None else [float(c) for c in costs]

    def finished(i: int, result: list[dict]) -> None:
        nonlocal done, done_cost
        done += 1
        done_cost += costs[i]
        on_done(i, result)
        elapsed = time.monotonic() - t0
        left = elapsed / max(done_cost, 1e-300) * (sum(costs) - done_cost)
        runs = f', {len(result)} runs' if kind == 'batch' else ''
        log(f'{kind} {done}/{len(jobs)} done ({names[i]}{runs}); '
            f'{elapsed:.0f} s so far, about {left:.0f} s to go')

    if scheduler is not None:
        _run_on_dask(function, jobs, names, finished, processes, scheduler, log)
    elif processes == 1:
        for i, job in enumerate(jobs):
            finished(i, _named(function, job, names[i]))
    else:
        with _worker_environment(), \
                ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context('spawn')) \
                as pool:
            pending = {pool.submit(function, job): i for i, job in enumerate(jobs)}
            while pending:
                ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in ready:
                    i = pending.pop(future)
                    try:
                        result = future.result()
                    except Exception as exc:  # noqa: BLE001 - named, with the cause
                        for other in pending:
                            other.cancel()
                        raise SweepError(f'batch {names[i]} failed: {exc.__class__.__name__}: '
                                         f'{exc}') from exc
                    finished(i, result)


def _named(function: Callable[[object], list[dict]], job: object, name: str) -> list[dict]:
    try:
        return function(job)
    except Exception as exc:  # noqa: BLE001 - named, with the cause
        raise SweepError(f'batch {name} failed: {exc.__class__.__name__}: {exc}') from exc


def _run_on_dask(function, jobs, names, finished, processes, scheduler, log) -> None:
    from dask.distributed import as_completed

    client, cluster = _dask_client(scheduler, processes)
    try:
        log(f'Dask scheduler {client.scheduler.address}: '
            f'{len(client.scheduler_info()["workers"])} worker(s)')
        futures = {client.submit(function, job, key=f'rths-batch-{names[i]}-{time.time_ns()}',
                                 retries=RETRIES, pure=False): i
                   for i, job in enumerate(jobs)}
        for future in as_completed(list(futures)):
            i = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - named, with the cause
                client.cancel(list(futures))
                raise SweepError(f'batch {names[i]} failed on the Dask cluster: '
                                 f'{exc.__class__.__name__}: {exc}') from exc
            finished(i, result)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
