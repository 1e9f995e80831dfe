"""Where a sweep's runs are computed: in this process (``local``) or on a Dask cluster (``dask``).

Both run the same unit of work, :func:`run_chunk`: validate each run's scenario and hand the
valid ones to :func:`flexjoint.scenario.batch.iter_batch` (the compiled batch engine where it applies),
so a run gives the same row wherever it is computed.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

from ...util.errors import InputError
from .design import Run

#: What every backend yields: finished (run, metrics row) pairs, a chunk at a time.
Chunk = list[tuple[Run, dict]]


def _invalid_row(exc: InputError) -> dict:
    return {"mise": math.nan, "status": f"invalid ({exc})", "loop": "none", "wall_time": 0.0}


def run_chunk(base: tuple[dict, Path | None], runs: Sequence[Run], threads: int | None = None) -> Chunk:
    """Metrics rows of ``runs``: overrides on ``base``, the raw scenario and the folder its
    relative files (a user's law, a robot file) are relative to. It does not warn (the sweep's
    own process warns once, for the base scenario).

    A run whose values the scenario schema refuses (a sampled negative stiffness, say) is a
    row with status ``invalid (...)``; a diverging run is a row with its status.
    """
    import numba

    from ...scenario.batch import iter_batch
    from ...scenario.schema import validate_raw

    base_raw, folder = base
    valid, rows = [], {}
    for run in runs:
        try:
            valid.append((run, validate_raw(base_raw, run.overrides, folder, parsed=True)))
        except InputError as exc:
            rows[run.run_id] = _invalid_row(exc)
    before = numba.get_num_threads()
    if threads is not None:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        for (run, _), row in zip(valid, iter_batch([sc for _, sc in valid], chunk=max(1, len(valid)), warn=False)):
            rows[run.run_id] = row
    finally:
        numba.set_num_threads(before)
    return [(run, rows[run.run_id]) for run in runs]


def local(base: tuple[dict, Path | None], runs: Sequence[Run], chunk: int,
          threads: int | None = None) -> Iterator[Chunk]:
    """Chunks of ``chunk`` runs, each on ``threads`` threads of this process (default: all cores)."""
    for i in range(0, len(runs), chunk):
        yield run_chunk(base, runs[i:i + chunk], threads)


def _client(scheduler: str | None, workers: int | None):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError("--backend", "dask is not installed; install the cluster extra: "
                         "pip install 'flexjoint[cluster]'") from None
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="15s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError("--scheduler", f"cannot reach a Dask scheduler at {scheduler!r} ({exc}); "
                             "give its address as tcp://HOST:PORT") from None
    import signal
    import threading

    # Ctrl-C reaches every process of the terminal's group: the workers (started ignoring it,
    # which they inherit) leave it to this process, which stops the sweep with one line
    ignore = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if ignore else None
    try:
        cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    finally:
        if ignore:
            signal.signal(signal.SIGINT, previous)
    return Client(cluster)


def dask(base: tuple[dict, Path | None], runs: Sequence[Run], chunk: int, scheduler: str | None = None,
         workers: int | None = None) -> Iterator[Chunk]:
    """Chunks computed as Dask tasks on an existing cluster (``scheduler``) or on a local one of
    ``workers`` processes. A task lost with a killed worker is recomputed by the scheduler on
    another worker; a task that kills workers repeatedly ends the sweep with an error."""
    client = _client(scheduler, workers)  # first: without dask, the one-line "install the cluster extra"
    from dask.distributed import as_completed

    futures = []
    try:
        shared = client.scatter([base], broadcast=True)[0]
        futures = [client.submit(run_chunk, shared, list(runs[i:i + chunk]), 1, pure=False)
                   for i in range(0, len(runs), chunk)]
        for future in as_completed(futures):
            yield future.result()
            future.release()
    finally:
        client.cancel(futures)
        cluster = client.cluster
        client.close()
        if cluster is not None and scheduler is None:
            cluster.close()
