"""``flexjoint.identify``: from a robot's log and its scenario to an identified model."""

from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np

from ...util.errors import InputError
from .data import read_log, split
from .derivatives import SPAN, Smoothing, check_length, smooth
from .result import Identification

FRICTIONS = (None, "coulomb")
#: Default speed scale of the friction's smooth sign, as a fraction of each joint's peak |theta'|.
FRICTION_VELOCITY_FRACTION = 0.01
#: Default output-error segment, s.
SEGMENT = 0.25
#: Placeholders for drive values a scenario for identification may leave out (only drive.r is
#: needed): the output-error fit starts from them where the data cannot say better.
PLACEHOLDERS = {"J": 1e-4, "B": 0.0, "K": 1e4}
#: Below this RMS variation of the spring deflection, in encoder counts, K is flagged.
MIN_COUNTS = 5.0


def scenario_for(data: Path, scenario) -> tuple:
    """The scenario of the arm (an object, a path or name, or the run folder's own
    scenario.toml) as (Scenario, {key: True for every drive value it did not give})."""
    from ...scenario.schema import Scenario, _read, validate_raw

    if isinstance(scenario, Scenario):
        return scenario, {}
    if scenario is None:
        own = data / "scenario.toml" if data.is_dir() else None
        if own is None or not own.is_file():
            raise InputError("--scenario", "is required: a scenario file whose [arm] and drive.r describe the arm of "
                                           "the log (a flexjoint run folder brings its own scenario.toml)")
        scenario = own
    raw, origin = _read(scenario)
    raw.setdefault("name", Path(str(scenario)).stem)
    drive = raw.setdefault("drive", {}) if isinstance(raw.get("drive", {}), dict) else raw["drive"]
    missing = {}
    if isinstance(drive, dict):
        for key, value in PLACEHOLDERS.items():
            if key not in drive:
                drive[key] = value
                missing[key] = True
    if "controller" not in raw:  # a scenario for identification need not control anything
        raw["controller"] = {"kind": "pd"}
        missing["controller"] = True
    base = Path(str(scenario)).resolve().parent if not origin.startswith("built-in") else None
    return validate_raw(raw, None, base), missing


def _friction_velocity(friction, given, scenario_drive, dtheta: np.ndarray) -> np.ndarray | None:
    if friction not in FRICTIONS:
        raise InputError("--friction", f"must be coulomb (or left out), got {friction!r}")
    if friction is None:
        if given is not None:
            raise InputError("--friction-velocity", "applies to --friction coulomb only")
        return None
    n = dtheta.shape[1]
    if given is not None:
        eps = np.broadcast_to(np.asarray(given, dtype=float).reshape(-1), (n,)).copy()
    elif scenario_drive.friction_velocity is not None:
        eps = np.asarray(scenario_drive.friction_velocity, dtype=float)
    else:
        eps = FRICTION_VELOCITY_FRACTION * np.max(np.abs(dtheta), axis=0)
    if not np.all(np.isfinite(eps) & (eps > 0)):
        raise InputError("--friction-velocity", f"must be > 0 rad/s on every joint, got {eps.tolist()} (a joint "
                                                "that never moves has no peak speed: give it)")
    return eps


def resolution(x: np.ndarray) -> np.ndarray:
    """Per column, the smallest step between two distinct values: an encoder's count (0 where
    the column has fewer than two values)."""
    out = np.zeros(x.shape[1])
    for i in range(x.shape[1]):
        steps = np.diff(np.unique(x[:, i]))
        out[i] = steps.min() if steps.size else 0.0
    return out


def deflection_warnings(log, signals, drive: dict, stop: int) -> list[str]:
    """A K whose spring deflection delta = r theta - q varies by less than ``MIN_COUNTS``
    encoder counts (RMS, from the identified motor equation, r K delta = tau_m - J theta'' -
    B theta' [- friction]) is one the encoders hardly see: its interval covers the
    quantisation error only as noise, which it is not."""
    r, th = drive["r"], signals.theta
    torque = signals.tau[0] - drive["J"] * th[2] - drive["B"] * th[1]
    if "Fc" in drive:
        torque = torque - drive["Fc"] * np.tanh(th[1] / drive["friction_velocity"])
    delta = (torque / (r * drive["K"]))[:stop]
    step = r * resolution(log.theta[:stop])
    if log.q is not None:
        step = np.hypot(step, resolution(log.q[:stop]))
    counts = np.std(delta, axis=0) / np.where(step > 0, step, np.inf)
    return [f"K_{i + 1}: the spring's deflection varies by only {counts[i]:.2g} encoder counts (RMS): the encoders "
            "hardly see it, and the interval does not cover their quantisation error" for i in range(log.n)
            if counts[i] < MIN_COUNTS]


def _checked(log, n: int, motor_only: bool):
    """A :class:`.data.Log` built in Python, checked as a file's would be (through a table)."""
    from .data import check_columns

    columns = {"t": log.t}
    for name, group in (("q", log.q), ("theta", log.theta), ("tau_m", log.tau), ("dq", log.dq),
                        ("dtheta", log.dtheta)):
        if group is not None:
            group = np.asarray(group, dtype=float).reshape(len(log.t), -1)
            columns.update({f"{name}_{i + 1}": group[:, i] for i in range(group.shape[1])})
    return check_columns(columns, log.source or "the log", n, not motor_only)


def _still(log, stop: int, friction: bool) -> None:
    """A joint whose motor encoder never changes over the fitted part leaves its rotor's
    parameters undetermined (zero columns of the regressor): named, exit 2."""
    theta = log.theta[:stop]
    span = np.ptp(theta, axis=0)
    still = [i for i in range(log.n) if not span[i] > 1e-12 * max(1.0, float(np.abs(theta[:, i]).max()))]
    if still:
        names = [f"{k}_{i + 1}" for i in still for k in ("J", "B") + (("Fc",) if friction else ())]
        raise InputError("DATA", f"the regressor is rank-deficient: the data do not excite {', '.join(names)} (joint "
                                 f"{', '.join(str(i + 1) for i in still)} never moves: its motor angle stays "
                                 f"{', '.join(f'{theta[0, i]:.6g}' for i in still)} rad); these parameters cannot be "
                                 "identified")


def identify(data, scenario=None, *, friction: str | None = None, links: bool = False, motor_only: bool = False,
             validate: float = 0.3, window: float = SPAN, cutoff: float | None = None,
             friction_velocity=None, segment: float = SEGMENT, hold: str = "linear",
             max_iterations: int = 30) -> Identification:
    """Identify the drive (K, J, B per joint; optionally Coulomb friction and the links' base
    inertial parameters) of the arm of ``scenario`` from the log ``data``.

    Parameters
    ----------
    data : str, Path or Log
        A CSV or Parquet time series with flexjoint's timeseries.csv columns (``t``, ``q_i``,
        ``theta_i``, ``tau_m_i``, optionally ``dq_i``, ``dtheta_i``), a ``flexjoint run``
        output folder, or a :class:`~flexjoint.studies.identification.data.Log` of arrays (checked
        alike; ``scenario`` is then required).
    scenario : Scenario, str or Path, optional
        The arm (its ``[arm]`` and the known ``drive.r``); its other drive values are the
        comparison column of the report and the output-error fit's fallback start. Default: a
        run folder's own scenario.toml.
    friction : {None, "coulomb"}
        Also identify motor-side Coulomb friction Fc tanh(theta' / eps).
    links : bool
        Also identify the links' base inertial parameters (link encoder needed).
    motor_only : bool
        Motor encoder and torque only: the output-error fit (:mod:`.output_error`).
    validate : float
        The last fraction of the log held out for validation (0: none).
    window : float
        Savitzky-Golay window span, s (:mod:`.derivatives`).
    cutoff : float, optional
        Parallel low-pass cutoff, Hz (default: from the window).
    friction_velocity : float or array_like, optional
        eps of the smooth sign, rad/s (default: the scenario's drive.friction_velocity, else 1 %
        of each joint's peak |theta'|).
    segment : float
        Output-error segment, s.
    hold : {"linear", "zoh"}
        The logged torque between samples, in every simulation.
    max_iterations : int
        Residual evaluations of the output-error fit.

    Returns
    -------
    Identification

    Raises
    ------
    InputError
        Bad data (missing columns, NaN rows, non-monotonic or duplicate t, too few samples), a
        rank-deficient regressor (naming the parameters it cannot determine), bad options.
    """
    from ...scenario.build import build

    if links and motor_only:
        raise InputError("--links", "needs the link encoder (q_i): it cannot be combined with --motor-only")
    if not (isinstance(max_iterations, int) and max_iterations >= 1):
        raise InputError("--max-iterations", f"must be a whole number >= 1, got {max_iterations!r}")
    if not (np.isfinite(segment) and segment > 0):
        raise InputError("--segment", f"must be > 0 s, got {segment}")
    from .data import Log

    given = data if isinstance(data, Log) else None
    data = Path(data.source or ".") if given is not None else Path(data)
    if given is not None and scenario is None:
        raise InputError("--scenario", "is required with a Log object: a scenario whose [arm] and drive.r describe "
                                       "the arm of the log")
    sc, missing = scenario_for(data, scenario)
    arm = build(sc)[0]
    log = read_log(data, arm.n, link_encoder=not motor_only) if given is None else _checked(given, arm.n, motor_only)
    smoothing = Smoothing.for_rate(log.rate, window, cutoff)
    stop = split(log, validate)
    check_length(stop, smoothing)
    _still(log, stop, friction is not None)
    t0 = time.perf_counter()
    signals = smooth(log, smoothing, motor_orders=3 if motor_only else 2, torque_orders=1 if motor_only else 0)
    eps = _friction_velocity(friction, friction_velocity, arm.drive, signals.theta[1])
    cost: dict = {}
    base = base_nominal = None
    if motor_only:
        from .output_error import fit_output_error

        result = fit_output_error(log, signals, arm, 0, stop, eps, segment, hold, max_iterations)
        fit, drive = result.fit, result.drive
        cost.update(simulations=result.simulations, records=result.records, iterations=result.iterations,
                    substeps=result.substeps, segment=segment, message=result.message,
                    start={k: np.asarray(v).tolist() for k, v in result.start.items()})
        method = "output-error"
    else:
        from .linear import fit_linear

        result = fit_linear(signals, arm, 0, stop, eps, links)
        fit, drive, base, base_nominal = result.fit, result.drive, result.base, result.base_truth
        method = "linear"
    cost["wall_time"] = time.perf_counter() - t0
    drive = {"r": np.asarray(arm.drive.r), **drive}
    bad = [f"{k}_{i + 1}" for k in ("J", "K") for i in range(arm.n) if not drive[k][i] > 0]
    if bad:
        raise InputError("DATA", f"the identified {', '.join(bad)} is not positive: these data do not determine it "
                                 "(a joint that barely moves, or a scenario whose arm is not the log's)")
    for key in ("B", "Fc"):
        if key in drive:
            drive[key] = np.maximum(drive[key], 0.0)  # a slightly negative damping is zero in the model
    if eps is not None:
        drive["friction_velocity"] = eps
    identified = _identified_scenario(sc, drive, log.source, method)
    warnings = list(fit.warnings) + deflection_warnings(log, signals, drive, stop)
    for key in ("B", "Fc"):
        if key in result.drive and np.any(result.drive[key] < 0):
            joints = [str(i + 1) for i, v in enumerate(result.drive[key]) if v < 0]
            warnings.append(f"{key} of joint {', '.join(joints)}: the estimate is negative; the model uses 0")
    nominal = {k: np.asarray(getattr(arm.drive, k)) for k in ("J", "B", "K", "Fc")
               if getattr(arm.drive, k) is not None and k not in missing}
    held = None
    validation = None
    if stop < log.t.size:
        from .validation import validate as run_validation

        held = (float(log.t[stop]), float(log.t[-1]))
        model = identified._built[0]
        states = None
        if motor_only:
            from .output_error import segment_states

            states = functools.partial(segment_states, signals, drive["r"], drive, eps=eps)
        validation = run_validation(log, signals, model, stop, hold, states)
    return Identification(method, fit.estimates, drive, fit.condition_number, warnings, identified, nominal,
                          log.source, (float(log.t[0]), float(log.t[stop - 1])), held, smoothing, fit, validation,
                          base, base_nominal, cost, eps)


def _identified_scenario(sc, drive: dict, source: str, method: str):
    """The scenario with the identified drive values (a validated, runnable Scenario)."""
    from ...scenario.schema import validate_raw

    raw = sc.model_dump(exclude_none=True)
    for section in ("model_error", "payload", "disturbance", "noise", "actuator"):
        given = getattr(sc, section).model_dump(exclude_unset=True, exclude_none=True)
        if given:
            raw[section] = given
        else:
            raw.pop(section, None)
    if sc.simulation.solver == "rk4":
        for key in ("rtol", "atol", "max_step"):
            raw["simulation"].pop(key, None)
    for key in ("J", "B", "K", "Fc", "friction_velocity"):
        if key in drive:
            raw["drive"][key] = [float(v) for v in drive[key]]
    raw["name"] = f"{sc.name}-identified"
    provenance = dict(raw.get("provenance") or {})
    provenance["identified"] = (f"drive J, B, K{', Fc, friction_velocity' if 'Fc' in drive else ''} identified "
                                f"by flexjoint identify ({method}) from {source}")
    study = provenance.get("dt_study")
    if isinstance(study, dict):  # a step-size study of the scenario's old drive
        provenance["dt_study"] = {**study, "applies": False,
                                  "applies_note": "this study is of the scenario before its drive was identified"}
    raw["provenance"] = provenance
    return validate_raw(raw)
