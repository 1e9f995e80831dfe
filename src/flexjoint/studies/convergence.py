"""Step-size convergence study: run a scenario at dt, dt/2, dt/4, ... and compare MISE."""

from __future__ import annotations

from dataclasses import dataclass

from ..scenario.api import simulate
from ..util.errors import InputError
from ..scenario.schema import Scenario, load_scenario


@dataclass(frozen=True)
class StudyRow:
    dt: float
    mise: float
    status: str
    wall_time: float
    change: float | None  # |MISE(dt) - MISE(2 dt)| / MISE(dt), None for the first row


def dt_study(scenario: Scenario | str, dts: list[float]) -> list[StudyRow]:
    """Simulate ``scenario`` at each step in ``dts`` (largest first) and report the relative
    MISE change from each step to the next smaller one.

    ``simulation.output_dt`` is kept fixed so that every run's MISE uses the same samples.
    """
    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if not dts:
        raise InputError("--dt", "give at least one step, e.g. --dt 5e-4 --dt 2.5e-4")
    repeated = sorted({dt for dt in dts if list(dts).count(dt) > 1})
    if repeated:
        raise InputError("--dt", f"{', '.join(f'{dt:g}' for dt in repeated)} s is given more than once; a study "
                                 "compares different steps (e.g. --dt 5e-4 --dt 2.5e-4)")
    rows: list[StudyRow] = []
    prev = None
    for dt in sorted(dts, reverse=True):
        sc = load_scenario_like(base, {"simulation.dt": dt})
        res = simulate(sc)
        mise = res.metrics["mise"]
        change = None if prev is None or res.diverged else abs(mise - prev) / abs(mise)
        rows.append(StudyRow(dt, mise, res.status, res.meta["wall_time"], change))
        prev = None if res.diverged else mise
    return rows


def load_scenario_like(base: Scenario, overrides: dict) -> Scenario:
    """A copy of ``base`` with dotted-key overrides, validated like a loaded scenario."""
    import tomllib

    from ..scenario.schema import dump_scenario, validate_raw

    raw = tomllib.loads(dump_scenario(base))
    return validate_raw(raw, overrides)


def format_study(rows: list[StudyRow]) -> str:
    """One line a run: dt, MISE, change against the previous (twice larger) step, status."""
    out = []
    for r in rows:
        ch = "" if r.change is None else f", change {100 * r.change:.3g}%"
        out.append(f"dt={r.dt:g} s: MISE={r.mise:.6g}{ch} [{r.status}, {r.wall_time:.1f} s wall]")
    return "; ".join(out)
