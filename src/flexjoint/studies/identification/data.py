"""A robot's log as identification data: read, checked, and split.

The columns are those of flexjoint's own ``timeseries.csv`` (:func:`flexjoint.scenario.io.timeseries_columns`):
``t`` (s), and per joint i = 1..n ``q_i`` (link encoder, rad), ``theta_i`` (motor encoder, rad),
``tau_m_i`` (motor torque, N m), and ``dq_i`` / ``dtheta_i`` (rad/s) where velocities were
measured. Other columns are ignored. A ``flexjoint run`` output folder is valid data (its
``timeseries.csv``). Every problem is one :class:`~flexjoint.util.errors.InputError` naming the data
and what is wrong.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...util.errors import InputError

#: Largest sample-spacing jitter accepted, as a fraction of the mean spacing.
MAX_JITTER = 0.01
FIELD = "DATA"


@dataclass(frozen=True)
class Log:
    """A uniformly sampled log of n joints.

    Attributes
    ----------
    t : ndarray (N,)
        Sample times, s, strictly increasing and uniformly spaced (to ``MAX_JITTER``).
    q, theta, tau : ndarray (N, n)
        Link angles (None without a link encoder), motor angles, rad; motor torques, N m.
    dq, dtheta : ndarray (N, n) or None
        Measured velocities, rad/s, where the log has them.
    source : str
        Where the log was read from.
    """

    t: np.ndarray
    q: np.ndarray | None
    theta: np.ndarray
    tau: np.ndarray
    dq: np.ndarray | None = None
    dtheta: np.ndarray | None = None
    source: str = ""

    @property
    def n(self) -> int:
        return self.theta.shape[1]

    @property
    def dt(self) -> float:
        """The sample period, s (the mean spacing)."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    @property
    def rate(self) -> float:
        """Samples per second, Hz."""
        return 1.0 / self.dt


def _table(path: Path) -> tuple[dict[str, np.ndarray], str]:
    """The columns of a CSV or Parquet file (or of a run folder's timeseries file)."""
    if path.is_dir():
        for name in ("timeseries.csv", "timeseries.parquet"):
            if (path / name).is_file():
                return _table(path / name)
        raise InputError(FIELD, f"{str(path)!r} is a folder without timeseries.csv or timeseries.parquet; give a "
                                "CSV or Parquet file, or a flexjoint run output folder")
    if not path.is_file():
        raise InputError(FIELD, f"file {str(path)!r} not found")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            import pyarrow.csv as pa_csv

            table = pa_csv.read_csv(path)
        elif suffix in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        else:
            raise InputError(FIELD, f"{str(path)!r} is neither .csv nor .parquet; give a CSV or Parquet time series "
                                    "with columns t, q_i, theta_i, tau_m_i")
    except InputError:
        raise
    except Exception as exc:  # pyarrow's parse errors: one line, naming the file
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(FIELD, f"{str(path)!r} cannot be read as {suffix[1:]}: {text}") from None
    columns = {}
    for name in table.column_names:
        try:
            columns[name] = np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)
        except (TypeError, ValueError):
            columns[name] = None  # not numeric: refused only if it is a column we need
    return columns, str(path)


def read_log(path: str | Path, n: int, link_encoder: bool = True) -> Log:
    """Read and check a log of ``n`` joints.

    Parameters
    ----------
    path : str or Path
        A ``.csv`` or ``.parquet`` file, or a ``flexjoint run`` output folder.
    n : int
        Joints of the arm (from the scenario).
    link_encoder : bool
        Whether ``q_i`` are required (False: motor-side data only; ``q_i`` are then ignored).

    Raises
    ------
    InputError
        ``DATA``: a missing or non-numeric column, a NaN row, a time column that is not strictly
        increasing (duplicate or decreasing ``t``) or not uniformly sampled, fewer than 2 samples.
    """
    columns, source = _table(Path(path))
    return check_columns(columns, source, n, link_encoder)


def check_columns(columns: dict, source: str, n: int, link_encoder: bool = True) -> Log:
    """The :class:`Log` of named columns (arrays, None where not numeric), checked as
    :func:`read_log` describes."""
    wanted = ["t"] + [f"{g}_{i + 1}" for g in (("q", "theta", "tau_m") if link_encoder else ("theta", "tau_m"))
                      for i in range(n)]
    missing = [c for c in wanted if c not in columns]
    if missing:
        more = f" (and {len(missing) - 3} more)" if len(missing) > 3 else ""
        raise InputError(FIELD, f"{source} has no column {', '.join(missing[:3])}{more}; it needs t, and per joint "
                                f"i = 1..{n} {'q_i, ' if link_encoder else ''}theta_i, tau_m_i (the names of "
                                "flexjoint's timeseries.csv)")
    optional = [f"{g}_{i + 1}" for g in ("dq", "dtheta") for i in range(n)]
    used = wanted + [c for c in optional if c in columns and (link_encoder or not c.startswith("dq"))]
    for c in used:
        if columns[c] is None:
            raise InputError(FIELD, f"{source}: column {c} is not numeric")
    t = columns["t"]
    if t.size < 2:
        raise InputError(FIELD, f"{source} has {t.size} sample(s); identification needs a time series")
    table = np.column_stack([columns[c] for c in used])
    bad = ~np.all(np.isfinite(table), axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        col = used[int(np.argmax(~np.isfinite(table[row])))]
        raise InputError(FIELD, f"{source}: {int(bad.sum())} row(s) hold NaN or infinite values (first: row {row + 1}, "
                                f"t = {t[row]:.6g} s, column {col}); remove or fill them")
    step = np.diff(t)
    if np.any(step <= 0):
        k = int(np.argmax(step <= 0))
        what = "repeats" if step[k] == 0 else "decreases"
        raise InputError(FIELD, f"{source}: t {what} at row {k + 2} (t = {t[k]:.6g} s, then {t[k + 1]:.6g} s); "
                                "t must be strictly increasing (sort the rows and drop duplicates)")
    mean = (t[-1] - t[0]) / (t.size - 1)
    jitter = np.abs(step - mean)
    if jitter.max() > MAX_JITTER * mean:
        k = int(np.argmax(jitter))
        raise InputError(FIELD, f"{source}: t is not uniformly sampled (a step of {step[k]:.6g} s at row {k + 2}, "
                                f"t = {t[k + 1]:.6g} s, against a mean of {mean:.6g} s); resample the log to a "
                                "uniform rate")

    def group(name):
        cols = [f"{name}_{i + 1}" for i in range(n)]
        return np.column_stack([columns[c] for c in cols]) if all(c in used for c in cols) else None

    return Log(t=t, q=group("q") if link_encoder else None, theta=group("theta"), tau=group("tau_m"),
               dq=group("dq") if link_encoder else None, dtheta=group("dtheta"), source=source)


def split(log: Log, validate: float) -> int:
    """The first sample of the held-out part: the last ``validate`` fraction of the log."""
    if not (0.0 <= validate < 1.0):
        raise InputError("--validate", f"must be a fraction in [0, 1) of the log to hold out (e.g. 0.3), got {validate}")
    return int(round(log.t.size * (1.0 - validate)))
