"""Scenarios: TOML files with provenance, validated, overridable with dotted keys.

``load_scenario("paper-sim1", overrides={"drive.K": 1e5})`` returns an immutable
:class:`Scenario`; :func:`flexjoint.scenario.build.build` turns it into the plant, controller and
reference objects.
Unknown keys are errors. Every error is an :class:`~flexjoint.util.errors.InputError` whose one-line
message names the field and what would be valid.
"""

from __future__ import annotations

import copy
import functools
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    SerializeAsAny,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from ..control.adaptive_fuzzy import FuzzyScaling
from ..control.registry import ControllerParams, params_model, parts, users_of
from ..util.errors import InputError

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
PerJointPositive = PositiveFloat | list[PositiveFloat]
PerJointNonNeg = NonNegFloat | list[NonNegFloat]

ADAPTIVE_ONLY = ("rtol", "atol", "max_step")
#: Scenario sections describing operating conditions beyond the paper's (all off by default).
CONDITION_SECTIONS = ("model_error", "payload", "disturbance", "noise", "actuator")


class _Strict(BaseModel):
    # strict: true is not 1.0 and "1" is not 1 (numbers are numbers, ints are taken as floats);
    # NaN and infinities are refused where they enter (a field that means "no limit" says so)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class LinkSpec(_Strict):
    d: float = Field(description="standard DH offset along z_(i-1), m")
    a: float = Field(description="standard DH length along x_i, m")
    alpha: float = Field(description="standard DH twist about x_i, rad")
    mass: PositiveFloat = Field(description="kg")
    com: list[float] = Field(min_length=3, max_length=3, description="m, in frame i")
    inertia: list[float] | list[list[float]] = Field(description="kg m^2 about the COM, frame-i axes")
    offset: float = Field(default=0.0, description="joint angle offset, rad (the link turns by q + offset)")


#: Largest gravity accepted, m/s^2 (100 g: beyond it a scenario is a typo, not an arm).
MAX_GRAVITY = 981.0


class ArmSpec(_Strict):
    preset: Literal["paper", "planar-two-link", "puma560-3links"] | None = Field(
        default=None, description="a built-in arm (default paper, unless links or urdf are given)")
    links: list[LinkSpec] | None = Field(default=None, description="a DH table, one entry per link (below)")
    urdf: str | None = Field(default=None, description="robot file, relative to the scenario file, or "
                                                       "example-robot-data:<path>")
    base: str | None = Field(default=None, description="the chain's base link in the robot file (default: the root)")
    tip: str | None = Field(default=None, description="the chain's end link (default: the single leaf)")
    gravity: list[float] = Field(default=[0.0, 0.0, -9.81], min_length=3, max_length=3,
                                 description="m/s^2, in the base frame (a robot file's root frame for arm.urdf)")

    @model_validator(mode="after")
    def _one_source(self) -> "ArmSpec":
        if self.urdf is not None and (self.links is not None or self.preset is not None):
            raise ValueError("give arm.urdf or arm.preset/arm.links, not both")
        if self.urdf is None and (self.base is not None or self.tip is not None):
            raise ValueError("arm.base and arm.tip name links of a robot file: set arm.urdf too")
        return self

    @field_validator("gravity")
    @classmethod
    def _physical(cls, g: list[float]) -> list[float]:
        big = max(abs(v) for v in g)
        if big > MAX_GRAVITY / 3**0.5 and sum(v * v for v in (x / big for x in g)) ** 0.5 * big > MAX_GRAVITY:
            raise ValueError(f"a gravity of {big:.3g} m/s^2 along one axis is above {MAX_GRAVITY:g} m/s^2 (100 g); "
                             "give it in m/s^2, e.g. [0, 0, -9.81]")
        return g


class DriveSpec(_Strict):
    r: PerJointPositive | None = Field(default=None, description="gear ratio, q = r theta (default for arm.urdf: "
                                                                 "1 / the file's transmission reductions)")
    J: PerJointPositive = Field(description="motor inertia, kg m^2")
    B: PerJointNonNeg = Field(description="motor damping, N m s/rad")
    K: PerJointPositive = Field(description="joint stiffness, N m/rad")
    R: PerJointPositive | None = Field(default=None, description="armature resistance, ohm (electric drive)")
    L: PerJointNonNeg | None = Field(default=None, description="armature inductance, H (0: quasi-static circuit)")
    kb: PerJointPositive | None = Field(default=None, description="back-EMF constant, V s/rad")
    km: PerJointPositive | None = Field(default=None, description="torque constant, N m/A")
    Fc: PerJointNonNeg | None = Field(default=None, description="motor-side Coulomb friction Fc tanh(theta' / "
                                                               "friction_velocity), N m")
    friction_velocity: PerJointPositive | None = Field(default=None, description="speed scale of the Coulomb "
                                                                               "friction's smooth sign, rad/s")


class InitialSpec(_Strict):
    q: list[float] | None = Field(default=None, description="initial link angles (default q_ref(0)), rad")
    preload: bool = Field(default=False, description="springs carry gravity at t = 0")


#: Parameters of each reference kind and their defaults (None: required).
REFERENCE_PARAMS = {
    "cubic": {"q0": 0.0, "q1": float(np.pi / 2), "duration": 20.0},
    "quintic": {"q0": 0.0, "q1": float(np.pi / 2), "duration": 20.0},
    "septic": {"q0": 0.0, "q1": float(np.pi / 2), "duration": 20.0},
    "sine": {"offset": 0.0, "amplitude": None, "frequency": None, "phase": 0.0},
    "fourier": {"offset": 0.0, "period": None, "sin": 0.0, "cos": 0.0},
}


class ReferenceSpec(_Strict):
    kind: Literal["cubic", "quintic", "septic", "sine", "fourier"] = Field(default="cubic", description="the "
                                                                                          "trajectory's form")
    q0: float | list[float] | None = Field(default=None, description="start, rad (rest-to-rest kinds)")
    q1: float | list[float] | None = Field(default=None, description="end, rad (rest-to-rest kinds)")
    duration: PositiveFloat | None = Field(default=None, description="s (rest-to-rest kinds)")
    offset: float | list[float] | None = Field(default=None, description="rad (sine, fourier)")
    amplitude: float | list[float] | None = Field(default=None, description="rad (sine)")
    frequency: PositiveFloat | None = Field(default=None, description="Hz (sine)")
    phase: float | list[float] | None = Field(default=None, description="rad (sine)")
    period: PositiveFloat | None = Field(default=None, description="s (fourier)")
    sin: float | list[float] | list[list[float]] | None = Field(
        default=None, description="rad, sin(k 2 pi t / period) coefficients, one row of harmonics per joint (fourier)")
    cos: float | list[float] | list[list[float]] | None = Field(
        default=None, description="rad, cos(k 2 pi t / period) coefficients, one row of harmonics per joint (fourier)")

    @model_validator(mode="before")
    @classmethod
    def _kind_params(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        kind = data.get("kind", "cubic")
        if not isinstance(kind, str) or kind not in REFERENCE_PARAMS:
            return data  # the Literal check reports it
        data = dict(data)
        wanted = REFERENCE_PARAMS[kind]
        for key in data:
            if key != "kind" and key in cls.model_fields and key not in wanted:
                raise ValueError(f"reference.{key} does not apply to kind = {kind!r}; its parameters are "
                                 f"{', '.join(wanted)}")
        for key, default in wanted.items():
            if data.get(key) is None:
                if default is None:
                    raise ValueError(f"reference.{key} is required for kind = {kind!r}")
                data[key] = default
        return data

    def params(self) -> dict[str, Any]:
        """The parameters of this kind (defaults filled in)."""
        return {k: getattr(self, k) for k in REFERENCE_PARAMS[self.kind]}


class ModelErrorSpec(_Strict):
    """Scale factors of the controller's model against the true plant (plant unchanged)."""

    mass: PerJointPositive = Field(default=1.0, description="link masses in the controller's model, x true")
    inertia: PerJointPositive = Field(default=1.0, description="link inertias in the controller's model, x true")
    J: PerJointPositive = Field(default=1.0, description="motor inertias in the controller's model, x true")
    K: PerJointPositive = Field(default=1.0, description="joint stiffness in the controller's model, x true")
    R: PerJointPositive = Field(default=1.0, description="armature resistance in the controller's model, x true "
                                                        "(electric drive)")


class PayloadSpec(_Strict):
    """A payload fixed to the end effector (plant only: controllers do not know it)."""

    mass: NonNegFloat = Field(default=0.0, description="kg")
    com: list[float] = Field(default=[0.0, 0.0, 0.0], min_length=3, max_length=3, description="m, last DH frame")
    inertia: list[float] | list[list[float]] = Field(default=[0.0, 0.0, 0.0], description="kg m^2 about its COM")

    @model_validator(mode="after")
    def _needs_mass(self) -> "PayloadSpec":
        extra = sorted(self.model_fields_set - {"mass"})
        if self.mass == 0 and extra:
            raise ValueError(f"payload.{extra[0]} is set but payload.mass = 0, so it would be ignored; set payload.mass")
        return self


class DisturbanceSpec(_Strict):
    """External link-side torque phi of eq. (39)."""

    kind: Literal["none", "constant", "step", "sine"] = Field(default="none", description="the disturbance's form")
    amplitude: float | list[float] = Field(default=0.0, description="N m per joint")
    start: NonNegFloat = Field(default=0.0, description="s (step)")
    frequency: PositiveFloat = Field(default=1.0, description="Hz (sine)")
    phase: float = Field(default=0.0, description="rad (sine)")

    @model_validator(mode="after")
    def _used(self) -> "DisturbanceSpec":
        uses = {"none": set(), "constant": {"amplitude"}, "step": {"amplitude", "start"},
                "sine": {"amplitude", "frequency", "phase"}}[self.kind]
        extra = sorted(self.model_fields_set - uses - {"kind"})
        if extra:
            raise ValueError(f"disturbance.{extra[0]} does not apply to kind = {self.kind!r} "
                             f"({', '.join(sorted(uses)) or 'no parameters'}); remove it or change disturbance.kind")
        return self


class NoiseSpec(_Strict):
    """Gaussian measurement noise (standard deviations), seeded."""

    q: PerJointNonNeg = Field(default=0.0, description="rad")
    dq: PerJointNonNeg = Field(default=0.0, description="rad/s")
    theta: PerJointNonNeg = Field(default=0.0, description="rad (motor side)")
    dtheta: PerJointNonNeg = Field(default=0.0, description="rad/s (motor side)")
    seed: Annotated[int, Field(ge=0)] = Field(default=0, description="seed of the draws (one per step, or per "
                                                                      "control period)")

    @property
    def active(self) -> bool:
        return any(np.any(np.asarray(getattr(self, k)) > 0) for k in ("q", "dq", "theta", "dtheta"))

    @model_validator(mode="after")
    def _used(self) -> "NoiseSpec":
        if "seed" in self.model_fields_set and not self.active:
            raise ValueError("noise.seed is set but every noise level is 0; set noise.q, noise.dq, noise.theta or noise.dtheta")
        return self


class ActuatorSpec(_Strict):
    tau_max: PerJointPositive | None = Field(default=None, description="motor torque limit, N m")
    v_max: PerJointPositive | None = Field(default=None, description="supply voltage limit of an electric drive, V")


class SimulationSpec(_Strict):
    engine: Literal["fast", "reference"] = Field(default="fast", description="fast: the compiled loop; reference: "
                                                                             "the NumPy path it is tested against")
    solver: Literal["rk4", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"] = Field(
        default="rk4", description="fixed-step RK4, or a scipy solve_ivp method")
    dt: PositiveFloat = Field(default=1e-3, description="the RK4 step (an adaptive solver's output spacing), s")
    t_final: PositiveFloat = Field(default=20.0, description="the simulated time, s")
    output_dt: PositiveFloat | None = Field(default=None, description="spacing of the stored samples, s (default dt)")
    control_rate: PositiveFloat | None = Field(default=None, description="Hz; sampled control with ZOH")
    rtol: PositiveFloat = Field(default=1e-8, description="relative tolerance (adaptive solvers)")
    atol: PositiveFloat = Field(default=1e-10, description="absolute tolerance (adaptive solvers)")
    max_step: PositiveFloat = Field(default=1e-3, description="largest step, s (adaptive solvers)")
    max_state: float = Field(default=1e4, gt=0, allow_inf_nan=True,
                             description="runaway limit on |state| (inf: no limit; a non-finite state still "
                                         "ends the run)")

    @field_validator("control_rate")
    @classmethod
    def _sampled_within_run(cls, rate: float | None, info: ValidationInfo) -> float | None:
        t_final = info.data.get("t_final")
        if rate is not None and t_final is not None and 1.0 / rate > t_final:
            raise ValueError(f"{rate:g} Hz samples every {1.0 / rate:g} s, longer than t_final = {t_final:g} s: "
                             f"the control would never be sampled after t = 0; raise it above {1.0 / t_final:g} Hz")
        return rate


class Scenario(_Strict):
    """A validated, immutable scenario. ``model_dump()`` gives the resolved dictionary."""

    name: str = Field(description="the scenario's name (the file's stem by default)")
    description: str = Field(default="", description="one line, for flexjoint list")
    provenance: dict[str, Any] = Field(default={}, description="where each value comes from (free-form table)")
    arm: ArmSpec = ArmSpec()
    drive: DriveSpec
    initial: InitialSpec = InitialSpec()
    reference: ReferenceSpec = ReferenceSpec()
    controller: SerializeAsAny[ControllerParams]
    simulation: SimulationSpec = SimulationSpec()
    model_error: ModelErrorSpec = ModelErrorSpec()
    payload: PayloadSpec = PayloadSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    noise: NoiseSpec = NoiseSpec()
    actuator: ActuatorSpec = ActuatorSpec()
    compare: dict[str, dict[str, Any]] = Field(
        default={}, description="per named controller of flexjoint compare, the gains this arm needs in place of "
                                "the table's (e.g. one gamma per joint)")
    _built: Any = PrivateAttr(default=None)  # (arm, controller, reference), built once by validate_raw

    def __getstate__(self):  # the built objects stay behind (a user law's class may not pickle)
        state = super().__getstate__()
        private = dict(state.get("__pydantic_private__") or {})
        private["_built"] = None
        return {**state, "__pydantic_private__": private}


_SECTIONS = {"arm": ArmSpec, "drive": DriveSpec, "initial": InitialSpec, "reference": ReferenceSpec,
             "simulation": SimulationSpec,
             "controller.compensator_scale": FuzzyScaling, "controller.dafc_scale": FuzzyScaling,
             "model_error": ModelErrorSpec, "payload": PayloadSpec, "disturbance": DisturbanceSpec,
             "noise": NoiseSpec, "actuator": ActuatorSpec}


def scenario_dir():
    """The folder of the built-in scenario files."""
    return resources.files("flexjoint") / "scenarios"


def list_scenarios() -> dict[str, str]:
    """Built-in scenario names and their descriptions."""
    out = {}
    for f in sorted(scenario_dir().iterdir(), key=lambda p: p.name.removesuffix(".toml")):
        if f.name.endswith(".toml"):
            out[f.name[:-5]] = tomllib.loads(f.read_text()).get("description", "")
    return out


def _read(name_or_path: str | Path) -> tuple[dict, str]:
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.exists():
            raise InputError("scenario", f"file {str(path)!r} not found")
        if not path.is_file():
            raise InputError("scenario", f"{str(path)!r} is not a regular file (a folder, a pipe or a device); "
                                         "give a .toml file")
        try:
            text, origin = path.read_text(encoding="utf-8"), str(path)
        except UnicodeDecodeError as exc:
            raise InputError("scenario", f"{str(path)!r} is not UTF-8 text (byte {exc.start}); save it as UTF-8") from None
    else:
        f = scenario_dir() / f"{name_or_path}.toml"
        if not f.is_file():
            raise InputError("scenario", f"unknown scenario {str(name_or_path)!r}; built-in ones: "
                             f"{', '.join(list_scenarios())} (or give a path to a .toml file)")
        text, origin = f.read_text(), f"built-in {name_or_path}"
    try:
        return tomllib.loads(text), origin
    except tomllib.TOMLDecodeError as exc:
        raise InputError("scenario", f"{origin} is not valid TOML: {exc}") from None


def parse_value(text: str) -> Any:
    """Parse an override value as TOML (numbers, booleans, arrays, quoted strings); bare words
    are taken as strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def plain(value: Any) -> Any:
    """A Python value as TOML would give it: NumPy arrays and scalars as lists and numbers,
    tuples as lists (what a Python user passes is taken wherever the same list would be)."""
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


def parse_assignment(item: str) -> tuple[str, str]:
    """Split ``key=value`` from the command line. The value stays text: :func:`load_scenario`
    parses it as TOML, once (so ``drive.K="1e5"``, a quoted string, stays a string)."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise InputError("--set", f"expected key=value (e.g. drive.K=1e5), got {item!r}")
    return key.strip(), value.strip()


def _expand_arm(raw: dict) -> None:
    arm = raw.setdefault("arm", {})
    if isinstance(arm, dict) and arm.get("urdf") is not None:
        return
    if isinstance(arm, dict) and arm.get("links") is None:
        preset = arm.setdefault("preset", "paper")  # no links and no preset: the paper's arm
        rigid = _preset_arm(preset)
        if rigid is not None:
            arm["links"] = copy.deepcopy(_preset_links(preset))
            arm.setdefault("gravity", rigid.gravity.tolist())


def _apply(raw: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    if parts[:2] == ["arm", "links"]:
        if isinstance(raw.get("arm"), dict) and raw["arm"].get("urdf") is not None:
            raise InputError(key, "this arm comes from a robot file (arm.urdf): edit the file, or use model_error "
                                  "or payload to vary it")
        _expand_arm(raw)
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            node = node[_index(node, part, ".".join(parts[:i]))]
        elif isinstance(node, dict):
            node = node.setdefault(part, {})
        else:
            raise InputError(key, f"{where} is a value, not a table; it has no field {parts[i + 1]!r}")
    last = parts[-1]
    if isinstance(node, list):
        node[_index(node, last, ".".join(parts[:-1]))] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise InputError(key, f"{'.'.join(parts[:-1])} is a value, not a table")


def _index(seq: list, part: str, where: str) -> int:
    if not part.isdigit() or not 1 <= int(part) <= len(seq):
        raise InputError(where, f"has {len(seq)} entries, numbered 1..{len(seq)}; got {part!r}")
    return int(part) - 1


def _format_error(exc: ValidationError) -> InputError:
    errors = exc.errors()
    # of the errors a union field raises, the longest location is the member the input matched
    err = max(errors, key=lambda e: (len(e["loc"]) if e["loc"][:2] == errors[0]["loc"][:2] else 0))
    # drop pydantic's union-member tags ("constrained-float", "list[float]") from the location
    path = [p for p in err["loc"] if isinstance(p, int) or not any(ch in p for ch in "[-")]
    path = [p for p in path if p not in ("float", "int", "str", "bool")]
    loc = ".".join(str(p + 1) if isinstance(p, int) else str(p) for p in path)
    if err["type"] == "extra_forbidden":
        parent = ".".join(str(p) for p in err["loc"][:-1] if not isinstance(p, int))
        model = _SECTIONS.get(parent, Scenario if not parent else None)
        if parent == "arm.links":
            model = LinkSpec
        valid = ", ".join(model.model_fields) if model else "see the docs"
        return InputError(loc, f"unknown key; valid keys{' in ' + parent if parent else ''}: {valid}")
    if err["type"] == "value_error":
        return InputError(loc, str(err["ctx"]["error"]))
    if err["type"] == "missing":
        parent = err["loc"][:-1]
        unknown = [e["loc"][-1] for e in errors if e["type"] == "extra_forbidden" and e["loc"][:-1] == parent]
        if unknown:
            import difflib

            near = difflib.get_close_matches(str(unknown[0]), [str(err["loc"][-1])], n=1, cutoff=0.5)
            where = ".".join(str(p) for p in (*parent, unknown[0]))
            return InputError(loc, f"is required, and {where} is not a key" +
                              (f" (a misspelling of {err['loc'][-1]}?)" if near else ""))
        return InputError(loc, "is required")
    got = err.get("input")
    got_text = "" if isinstance(got, dict) else f" (got {got!r})"
    fix = ""
    if isinstance(got, str) and err["type"] in ("float_type", "int_type", "list_type", "bool_type") \
            and not isinstance(parse_value(got), str):
        fix = "; write it without quotes"
    elif err["type"] == "string_type" and isinstance(got, (int, float, bool)):
        fix = "; write it in quotes"
    return InputError(loc, f"{err['msg']}{got_text}{fix}")


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path, and apply dotted-key overrides.

    Parameters
    ----------
    name_or_path : str or Path
        ``"paper-sim1"`` etc. (see :func:`list_scenarios`) or a path to a ``.toml`` file.
    overrides : dict, optional
        ``{"drive.K": 1e5, "simulation.dt": 5e-4, ...}``; values may be strings, parsed as TOML.

    Returns
    -------
    Scenario
        Validated and resolved (the arm's links are filled in from its preset; a user law's
        file in ``controller.kind`` is resolved relative to the scenario file).
    """
    raw, origin = _read(name_or_path)
    raw.setdefault("name", Path(str(name_or_path)).stem)
    return validate_raw(raw, overrides, scenario_folder(name_or_path, origin))


def scenario_folder(name_or_path: str | Path, origin: str) -> Path | None:
    """The folder a scenario's relative files (``controller.kind = "my_laws.py:..."``,
    ``arm.urdf``) are relative to: the scenario file's; None for a built-in scenario (the working
    folder)."""
    return None if origin.startswith("built-in") else Path(str(name_or_path)).resolve().parent


def _controller_section(raw: dict, overridden: set[str], file_kind: Any, base: Path | None) -> None:
    """Validate ``raw["controller"]`` against its kind's parameter model (in place).

    A key no part of the kind takes is refused when an override sets it, or when the file's own
    kind does not take it either; a key only an override of ``controller.kind`` made unused is
    dropped (the resolved scenario no longer lists it).
    """
    section = raw.get("controller")
    if not isinstance(section, dict):
        raise InputError("controller", "is required: a table with kind = \"fl\", \"fl+compensator\", ...")
    section = dict(section)
    kind = section.get("kind")
    classes = parts(kind, base)
    kind = "+".join(_normal_part(k.strip(), base) for k in kind.split("+"))
    section["kind"] = kind
    model = params_model(kind, classes)
    before = None
    if file_kind is not None and file_kind != kind and "controller.kind" in overridden:
        try:
            before = params_model(file_kind, parts(file_kind, base))
        except InputError:
            before = None
    for key in [k for k in section if k not in model.model_fields]:
        from_override = any(o == f"controller.{key}" or o.startswith(f"controller.{key}.") for o in overridden)
        if before is not None and key in before.model_fields and not from_override:
            del section[key]
            continue
        users = users_of(key)
        if users:
            raise InputError(f"controller.{key}", f"is used only by the {' or '.join(sorted(users))} part, and "
                                                  f"controller.kind is {kind!r}; remove it or add that part")
        raise InputError(f"controller.{key}", f"unknown key; valid keys for kind {kind!r}: "
                                              f"{', '.join(model.model_fields)}")
    try:
        raw["controller"] = model.model_validate(section)
    except ValidationError as exc:
        err = _format_error(exc)
        raise InputError(f"controller.{err.field}", err.problem) from None
    if before is not None:
        kept = [k for k in section if k != "kind" and k in before.model_fields and
                not any(o == f"controller.{k}" or o.startswith(f"controller.{k}.") for o in overridden)]
        if kept:
            _notice(f"controller.kind = {kind!r} keeps the scenario's {', '.join(f'controller.{k}' for k in kept)} "
                    "in place of its own defaults (set them too to change them)")


_noticed: set = set()


def _notice(text: str) -> None:
    """One line on stderr, once per process."""
    if text not in _noticed:
        _noticed.add(text)
        import sys

        print(f"flexjoint: note: {text}", file=sys.stderr, flush=True)


def _short(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}={_short(v)}" for k, v in value.items()) + "}"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    return str(value)


def _record_overrides(raw: dict, overrides: dict) -> None:
    """A changed scenario says so: its name gets the overrides (``paper-sim1 (drive.K=5e+04)``),
    its provenance lists them, and a step-size study of the unchanged scenario is marked as not
    applying."""
    text = ", ".join(f"{k}={_short(v)}" for k, v in overrides.items())
    if isinstance(raw.get("name", ""), str):  # else the schema refuses it, as it stands
        raw["name"] = f"{raw.get('name', 'scenario')} ({text})"
    provenance = dict(raw.get("provenance") or {}) if isinstance(raw.get("provenance"), dict) else {}
    provenance["overrides"] = text
    study = provenance.get("dt_study")
    if isinstance(study, dict):
        provenance["dt_study"] = {**study, "applies": False,
                                  "applies_note": "this study is of the scenario without the overrides above"}
    raw["provenance"] = provenance


def _robot_file(raw: dict, base: Path | None) -> None:
    """``arm.urdf`` as an absolute path (relative paths are relative to the scenario file)."""
    arm = raw.get("arm")
    path = arm.get("urdf") if isinstance(arm, dict) else None
    if isinstance(path, str) and path:
        from ..model.urdf import PACKAGE_PREFIX

        if not path.startswith(PACKAGE_PREFIX) and not Path(path).expanduser().is_absolute():
            arm["urdf"] = str(((base or Path.cwd()) / Path(path).expanduser()).resolve())


def _normal_part(part: str, base: Path | None) -> str:
    """A user law's file as an absolute path (so the resolved scenario runs from anywhere)."""
    where, sep, name = part.rpartition(":")
    if sep and where.endswith(".py") and not Path(where).is_absolute():
        return f"{((base or Path.cwd()) / where).resolve()}:{name}"
    return part


def validate_raw(raw: dict, overrides: dict[str, Any] | None = None, base: Path | None = None,
                 parsed: bool = False) -> Scenario:
    """Apply overrides to a raw scenario dictionary, validate it, check every value is used, and
    build its objects once (model-level checks: inertia definiteness, per-joint sizes).

    Override values that are strings are parsed as TOML, unless ``parsed`` says they already
    were (a sweep's design values): a value is parsed once, so a quoted string stays a string."""
    raw = copy.deepcopy(raw)
    overrides = {} if overrides is None else overrides
    if not isinstance(overrides, dict) or not all(isinstance(k, str) and k for k in overrides):
        raise InputError("overrides", f"must be a dict of dotted keys to values, e.g. {{\"drive.K\": 1e5}}; got "
                                      f"{type(overrides).__name__} {str(overrides)[:60]}")
    overrides = {k: plain(parse_value(v) if isinstance(v, str) and not parsed else v) for k, v in overrides.items()}
    file_kind = raw.get("controller", {}).get("kind") if isinstance(raw.get("controller"), dict) else None
    solver_before = raw.get("simulation", {}).get("solver", "rk4") if isinstance(raw.get("simulation"), dict) else "rk4"
    for key, value in overrides.items():
        _apply(raw, key, value)
    if overrides:
        _record_overrides(raw, overrides)
    _expand_arm(raw)
    _robot_file(raw, base)
    _controller_section(raw, set(overrides), file_kind, base)
    try:
        scenario = Scenario.model_validate(raw)
    except ValidationError as exc:
        raise _format_error(exc) from None
    _check_used(scenario, set(overrides), solver_before)
    from .build import build

    try:
        scenario._built = build(scenario)
    except (ValueError, TypeError, ArithmeticError, np.linalg.LinAlgError) as exc:
        if isinstance(exc, InputError):
            raise
        # a model-level check without its own message: still one line, naming what was built
        raise InputError("scenario", f"its values do not make an arm, drive and controller "
                                     f"({type(exc).__name__}: {exc})") from None
    _check_user_laws(scenario)
    return scenario


def _check_user_laws(scenario: Scenario) -> None:
    """A user's law that cannot compile is refused at validation, naming its file and line."""
    from .build import plant_conditions

    arm, controller, reference = scenario._built
    parts_ = getattr(controller, "parts", (controller,))
    if scenario.simulation.engine != "fast" or all(type(c).__module__.startswith("flexjoint.") for c in parts_):
        return
    from ..engine.specialised import check, plan

    conditions = plant_conditions(scenario, arm.n)
    compiled = plan(arm, controller, reference, conditions.get("disturbance"), "noise" in conditions)
    if compiled is not None:
        check(compiled)


def unused_keys(scenario: Scenario) -> list[str]:
    """Dotted keys that the scenario's solver does not use (a controller kind's model holds only
    its own keys)."""
    return sorted(f"simulation.{k}" for k in ADAPTIVE_ONLY) if scenario.simulation.solver == "rk4" else []


def _check_used(scenario: Scenario, overridden: set[str], solver_before: str) -> None:
    """Refuse adaptive-solver keys an rk4 run would ignore (nothing a user asks for is silently
    dropped); keys only an override of ``simulation.solver`` made unused are dropped."""
    given = {f"simulation.{k}" for k in scenario.simulation.model_fields_set}
    for key in unused_keys(scenario):
        if key in overridden or (key in given and solver_before == "rk4"):
            raise InputError(key, "applies only to adaptive solvers (simulation.solver = \"DOP853\", \"RK45\", "
                                  "\"Radau\", ...); rk4 uses simulation.dt")


def dump_scenario(scenario: Scenario) -> str:
    """The resolved scenario as TOML text: every value the run uses, defaults included."""
    import tomli_w

    data = scenario.model_dump(exclude_none=True)
    # condition sections hold only what was asked for (their other keys would not apply)
    for section in CONDITION_SECTIONS:
        given = getattr(scenario, section).model_dump(exclude_unset=True, exclude_none=True)
        if section == "noise" and scenario.noise.active:
            given["seed"] = scenario.noise.seed  # the seed a noisy run used is always written
        if given:
            data[section] = given
        else:
            data.pop(section, None)
    for key in unused_keys(scenario):
        section, name = key.split(".")
        data[section].pop(name, None)
    return tomli_w.dumps(data)


@functools.lru_cache(maxsize=None)
def _preset_links(preset: str) -> list[dict]:
    return [_link_dict(ln) for ln in _preset(preset).links]


def _link_dict(link) -> dict:
    return {"d": link.d, "a": link.a, "alpha": link.alpha, "mass": link.mass, "com": link.com.tolist(),
            "inertia": np.diag(link.inertia).tolist() if np.allclose(link.inertia, np.diag(np.diag(link.inertia)))
            else link.inertia.tolist(), "offset": link.offset}


def _preset_arm(preset: str | None):
    if preset is None:
        return None
    if not isinstance(preset, str):
        raise InputError("arm.preset", f"unknown preset {preset!r}; choose one of paper, planar-two-link, "
                                       "puma560-3links")
    return _preset(preset)


@functools.lru_cache(maxsize=None)
def _preset(preset: str):  # an immutable RigidArm: built once
    from ..model import presets

    table = {"paper": presets.paper_rigid_arm, "planar-two-link": presets.planar_two_link,
             "puma560-3links": presets.puma560_three_links}
    if preset not in table:
        raise InputError("arm.preset", f"unknown preset {preset!r}; choose one of {', '.join(table)}")
    return table[preset]()
