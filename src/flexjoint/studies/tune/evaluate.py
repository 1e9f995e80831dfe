"""Running the trials of a study: every trial's scenario set as runs of the compiled batch engine,
locally or on a Dask cluster, through the units of work of :mod:`flexjoint.studies.sweep.backends`.

A batch of trials is one list of runs (trial-major), cut into chunks; the rows come back by run,
whatever the order the chunks finish in, so a trial's result does not depend on the backend, the
threads or the chunking (a run's row is the same on any of them, to the bit).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..sweep.backends import run_chunk
from ..sweep.design import Run

#: Runs per unit of work: a chunk fills the SIMD lanes twice and keeps Ctrl-C responsive.
CHUNK = 16


@dataclass
class Evaluator:
    """Rows of runs, on ``backend`` ("local": this process, ``threads`` threads; "dask": a
    cluster at ``scheduler``, or a local one of ``workers`` processes)."""

    base: tuple[dict, Path | None]
    backend: str = "local"
    threads: int | None = None
    scheduler: str | None = None
    workers: int | None = None
    chunk: int = CHUNK

    def __post_init__(self):
        self._client = None

    def rows(self, runs: list[Run], stop: threading.Event | None = None,
             done: Callable[[int], None] | None = None) -> list[dict] | None:
        """The row of every run, in order; None if ``stop`` was set before they all finished.
        ``done(count)`` is called as chunks finish. Locally the runs go as one call (the batch
        engine groups them by structure and fills its SIMD lanes); on Dask in chunks."""
        if self.backend == "local":
            size = len(runs)
        else:  # about two tasks per worker thread, so every worker has work
            threads = sum(self._cluster().nthreads().values()) or 1
            size = min(self.chunk, max(1, -(-len(runs) // (2 * threads))))
        chunks = [runs[i:i + size] for i in range(0, len(runs), max(size, 1))]
        found: dict[str, dict] = {}
        if self.backend == "local":
            for part in chunks:
                if stop is not None and stop.is_set():
                    return None
                for run, row in run_chunk(self.base, part, self.threads):
                    found[run.run_id] = row
                if done:
                    done(len(part))
        else:
            from dask.distributed import as_completed

            client = self._cluster()
            shared = client.scatter([self.base], broadcast=True)[0]
            futures = [client.submit(run_chunk, shared, part, 1, pure=False) for part in chunks]
            try:
                for future in as_completed(futures):
                    if stop is not None and stop.is_set():
                        return None
                    part = future.result()
                    for run, row in part:
                        found[run.run_id] = row
                    future.release()
                    if done:
                        done(len(part))
            finally:
                client.cancel(futures)
        if stop is not None and stop.is_set() and len(found) < len(runs):
            return None
        return [found[run.run_id] for run in runs]

    def _cluster(self):
        if self._client is None:
            from ..sweep.backends import _client

            self._client = _client(self.scheduler, self.workers)
        return self._client

    def close(self) -> None:
        if self._client is not None:
            cluster = self._client.cluster
            self._client.close()
            if cluster is not None and self.scheduler is None:
                cluster.close()
            self._client = None


def trial_runs(trial: int, overrides: dict[str, Any], cases: list) -> list[Run]:
    """The runs of one trial: its overrides with each case's on top, ids ``<trial>:<case>``."""
    return [Run(f"{trial}:{k}", {**overrides, **case.overrides}, 0, 0) for k, case in enumerate(cases)]


def batch_runs(trials: list[tuple[int, dict[str, Any]]], cases: list) -> list[Run]:
    """The runs of a batch of ``(trial number, overrides)``, case by case: the runs of one
    case share their structure, so a chunk of them fills the SIMD lanes of one compiled group."""
    per_trial = [trial_runs(number, over, cases) for number, over in trials]
    return [runs[k] for k in range(len(cases)) for runs in per_trial]
