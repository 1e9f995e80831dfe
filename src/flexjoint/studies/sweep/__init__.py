"""Sweeps and Monte Carlo studies: many runs of one scenario, one table row per run.

- :mod:`~flexjoint.studies.sweep.design`: grid and sampled keys, seeded draws, stable run ids;
- :mod:`~flexjoint.studies.sweep.backends`: ``local`` (this process, compiled batch engine) and ``dask``;
- :mod:`~flexjoint.studies.sweep.runner`: :func:`run_sweep`, resuming, atomic writes, Ctrl-C;
- :mod:`~flexjoint.studies.sweep.store`: the table format (Parquet or CSV);
- :mod:`~flexjoint.studies.sweep.plot`: line plots, heatmaps and the summary of a finished table.
"""

from .runner import SweepInterrupted, SweepResult, SweepStopped, run_sweep
from .store import find_table, read_table

__all__ = ["run_sweep", "SweepResult", "SweepInterrupted", "SweepStopped", "find_table", "read_table"]
