"""Many runs at once, keeping only their metrics: Monte Carlo studies, gain sweeps, batches.

:func:`run_batch` takes scenarios (any iterable, consumed in chunks so memory stays bounded),
runs those with a compiled form in parallel threads of the compiled loop
(:func:`flexjoint.engine.run.run_batch`, one structure per group), and the rest one by one through
:func:`flexjoint.simulate`. Each run gives the row :func:`flexjoint.results.metrics.summary` would give
for its full simulation, accumulated during the run instead of from stored time series.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from .api import prepare, warn_short_horizon
from ..util.errors import InputError
from ..results.metrics import summary
from .schema import Scenario
from ..engine.simulate import RK4, _rk4_grid, compiled_status, simulate_closed_loop


@dataclass(frozen=True)
class _Job:
    index: int
    key: tuple
    plan: object  # flexjoint.engine.specialised.Plan
    pf: np.ndarray
    s0: np.ndarray
    grid: tuple  # dt, steps, every, hold, max_state


def _job(index: int, scenario: Scenario, warn: bool = True):
    """The compiled job of a scenario, or the prepared arguments of a Python-loop run."""
    from ..engine.specialised import plan, with_tau_max

    scenario, arm, controller, reference, kw = prepare(scenario)
    if warn:
        warn_short_horizon(scenario)
    solver = kw["solver"]
    compiled = None
    if isinstance(solver, RK4) and kw["engine"] == "fast" and "noise" not in kw:
        compiled = plan(arm, controller, reference, kw.get("disturbance"))
    if compiled is None:
        return None, (arm, controller, reference, kw)
    s0 = np.concatenate((kw["x0"], controller.init()))
    meta: dict = {}
    steps, every, hold = _rk4_grid(arm, solver.dt, kw["t_final"], s0, kw["control_rate"], kw["output_dt"], meta,
                                   keep=False)  # metrics only: no time series held
    pf = with_tau_max(compiled, kw.get("tau_max") if kw.get("v_max") is None else kw["v_max"])  # the input limit
    grid = (solver.dt, steps, every, hold or 0, float(kw["max_state"]))
    return _Job(index, (compiled.identity(), s0.size, grid), compiled, pf, s0, grid), None


def _rows_from_acc(accs: np.ndarray, ends: np.ndarray, n: int, dt: float, max_state: float) -> list[dict]:
    from ..engine.fused import ACC_HEAD, ACC_MAX_JOINT, ACC_T0, ACC_TPREV, ACC_TRAP, ACC_U2

    rows = []
    for acc, (k_out, k, code, peak) in zip(accs, ends):
        span = acc[ACC_TPREV] - acc[ACC_T0]
        ok = k_out >= 2 and span > 0
        h = ACC_HEAD
        rows.append({
            "mise": float(acc[ACC_TRAP] / span) if ok else math.nan,
            "rms_error": (np.sqrt(acc[h:h + n] / span) if ok else np.full(n, np.nan)).tolist(),
            "max_abs_error": acc[h + n:h + 2 * n].tolist(),
            "max_abs_torque": acc[h + 2 * n:h + 3 * n].tolist(),
            "rms_torque": _rms(acc, ACC_U2, n, span, ok),
            "max_abs_joint_torque": acc[h + ACC_MAX_JOINT * n:h + (ACC_MAX_JOINT + 1) * n].tolist(),
            "status": compiled_status(int(code), int(k), dt, float(peak), max_state),
            "t_final": float(acc[ACC_TPREV]),
        })
    return rows


def _rms(acc: np.ndarray, block: int, n: int, span: float, ok: bool) -> list[float]:
    """Per-joint RMS over the run of the trapezoid held in ``block`` of ``acc``."""
    from ..engine.fused import ACC_HEAD

    start = ACC_HEAD + block * n
    return (np.sqrt(acc[start:start + n] / span) if ok else np.full(n, np.nan)).tolist()


def _failed_row(n: int, status: str) -> dict:
    nan = [math.nan] * n
    return {"mise": math.nan, "rms_error": nan, "max_abs_error": nan, "max_abs_torque": nan, "rms_torque": nan,
            "max_abs_joint_torque": nan,
            "status": status, "t_final": math.nan}


def _run_chunk(scenarios: list[Scenario], start: int, warn: bool = True) -> list[dict]:
    from ..engine.run import run_batch as run_compiled

    rows: list[dict | None] = [None] * len(scenarios)
    groups: dict[tuple, list[_Job]] = {}
    for i, sc in enumerate(scenarios):
        try:
            job, python_run = _job(start + i, sc, warn)
        except InputError as exc:  # e.g. a step above this variant's RK4 stability bound
            n = sc._built[0].n if sc._built is not None else len(sc.arm.links or ())
            rows[i] = {**_failed_row(n, f"invalid ({exc})"), "loop": "none", "wall_time": 0.0}
            continue
        if job is None:
            arm, controller, reference, kw = python_run
            t0 = time.perf_counter()
            try:
                row = summary(simulate_closed_loop(arm, controller, reference, **kw))
            except (ArithmeticError, np.linalg.LinAlgError) as exc:  # a numerical failure is a row
                row = _failed_row(arm.n, f"failed ({type(exc).__name__}: {exc})")
            rows[i] = {**row, "loop": "python", "wall_time": time.perf_counter() - t0}
        else:
            groups.setdefault(job.key, []).append(job)
    for jobs in groups.values():
        dt, steps, every, hold, max_state = jobs[0].grid
        t0 = time.perf_counter()
        accs, ends, _ = run_compiled([j.plan for j in jobs], np.array([j.pf for j in jobs]),
                                     np.array([j.s0 for j in jobs]), dt, steps, every, hold, max_state)
        share = (time.perf_counter() - t0) / len(jobs)
        layout = jobs[0].plan.layout
        electric = "plant.drive.km" in layout.blocks
        n = jobs[0].plan.n
        for job, acc, row in zip(jobs, accs, _rows_from_acc(accs, ends, n, dt, max_state)):
            if electric:  # the input's running peak is the voltage's; the motor torque is km i
                from ..engine.fused import ACC_HEAD, ACC_I2, ACC_T0, ACC_TPREV

                h = ACC_HEAD
                km = job.pf[layout.offset("plant.drive.km"):layout.offset("plant.drive.km") + n]
                current = acc[h + 4 * n:h + 5 * n]
                span = acc[ACC_TPREV] - acc[ACC_T0]
                rms_i = np.asarray(_rms(acc, ACC_I2, n, span, span > 0))
                row = {**row, "max_abs_voltage": row["max_abs_torque"], "max_abs_torque": (km * current).tolist(),
                       "rms_voltage": row["rms_torque"], "rms_torque": (km * rms_i).tolist(),
                       "max_abs_current": current.tolist(), "electrical_energy": acc[h + 5 * n:h + 6 * n].tolist()}
            rows[job.index - start] = {**row, "loop": "compiled-batch", "wall_time": share}
    return rows  # type: ignore[return-value]


def iter_batch(scenarios: Iterable[Scenario], chunk: int = 256, warn: bool = True) -> Iterator[dict]:
    """Metrics rows of ``scenarios``, in order, computed ``chunk`` runs at a time.

    Each row holds :func:`flexjoint.results.metrics.summary`'s keys (mise, rms_error, max_abs_error,
    max_abs_torque, status, t_final), ``loop`` ("compiled-batch" or "python") and ``wall_time``
    (s; for a compiled group, the group's wall time over its size, so the rows add up to the
    wall time). A diverging run is a row with its status, and so is a run the engine refuses
    before it starts (``invalid (...)``, e.g. a step above its RK4 stability bound). With ``warn``,
    a ``t_final`` that ends before a rest-to-rest reference does warns once per process.
    """
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    buf: list[Scenario] = []
    start = 0
    for sc in scenarios:
        buf.append(sc)
        if len(buf) == chunk:
            yield from _run_chunk(buf, start, warn)
            start += len(buf)
            buf = []
    if buf:
        yield from _run_chunk(buf, start, warn)


def run_batch(scenarios: Iterable[Scenario], chunk: int = 256, threads: int | None = None) -> list[dict]:
    """All rows of :func:`iter_batch`, with the compiled groups on ``threads`` threads
    (default: numba's, i.e. every core)."""
    import numba

    if threads is None:
        return list(iter_batch(scenarios, chunk))
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        return list(iter_batch(scenarios, chunk))
    finally:
        numba.set_num_threads(before)
