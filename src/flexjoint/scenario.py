"""Scenarios: TOML files with provenance, validated, overridable with dotted keys.

``load_scenario("paper-sim1", overrides={"drive.K": 1e5})`` returns an immutable
:class:`Scenario`; :func:`flexjoint.build.build` turns it into the plant, controller and
reference objects.
Unknown keys are errors. Every error is an :class:`~flexjoint.errors.InputError` whose one-line
message names the field and what would be valid.
"""

from __future__ import annotations

import copy
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import InputError

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
PerJointPositive = PositiveFloat | list[PositiveFloat]
PerJointNonNeg = NonNegFloat | list[NonNegFloat]
Weights = float | list[float] | list[list[float]]

#: Controller parts, joined with '+' in controller.kind (see docs/controllers.md).
CONTROLLER_PARTS = ("fl", "dafc", "compensator", "pd", "pd-ff", "sp", "efl")
#: Which controller parts each controller key configures (a key no chosen part uses is an error).
CONTROLLER_KEY_PARTS = {
    "kp": {"fl", "sp"}, "kd": {"fl", "sp"}, "alpha": {"dafc"}, "y0": {"dafc"}, "dafc_scale": {"dafc"},
    "gamma": {"compensator"}, "f0": {"compensator"}, "compensator_scale": {"compensator"},
    "k1": {"dafc", "compensator"}, "k2": {"dafc", "compensator"}, "Q": {"dafc", "compensator"},
    "sigma": {"dafc", "compensator"}, "sigma_mod": {"dafc", "compensator"},
    "weight_bound": {"dafc", "compensator"}, "pd_kp": {"pd", "pd-ff"}, "pd_kd": {"pd", "pd-ff"},
    "kv": {"sp"}, "efl_poles": {"efl"},
}
ADAPTIVE_ONLY = ("rtol", "atol", "max_step")
#: Scenario sections describing operating conditions beyond the paper's (all off by default).
CONDITION_SECTIONS = ("model_error", "payload", "disturbance", "noise", "actuator")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class LinkSpec(_Strict):
    d: float
    a: float
    alpha: float
    mass: PositiveFloat = Field(description="kg")
    com: list[float] = Field(min_length=3, max_length=3, description="m, in frame i")
    inertia: list[float] | list[list[float]] = Field(description="kg m^2 about the COM, frame-i axes")
    offset: float = 0.0


class ArmSpec(_Strict):
    preset: Literal["paper", "planar-two-link", "puma560-3links"] | None = None
    links: list[LinkSpec] | None = None
    gravity: list[float] = Field(default=[0.0, 0.0, -9.81], min_length=3, max_length=3)


class DriveSpec(_Strict):
    r: PerJointPositive = Field(description="gear ratio, q = r theta")
    J: PerJointPositive = Field(description="motor inertia, kg m^2")
    B: PerJointNonNeg = Field(description="motor damping, N m s/rad")
    K: PerJointPositive = Field(description="joint stiffness, N m/rad")


class InitialSpec(_Strict):
    q: list[float] | None = Field(default=None, description="initial link angles (default q_ref(0)), rad")
    preload: bool = Field(default=False, description="springs carry gravity at t = 0")


#: Parameters of each reference kind and their defaults (None: required).
REFERENCE_PARAMS = {
    "cubic": {"q0": 0.0, "q1": float(np.pi / 2), "duration": 20.0},
    "quintic": {"q0": 0.0, "q1": float(np.pi / 2), "duration": 20.0},
    "septic": {"q0": 0.0, "q1": float(np.pi / 2), "duration": 20.0},
    "sine": {"offset": 0.0, "amplitude": None, "frequency": None, "phase": 0.0},
}


class ReferenceSpec(_Strict):
    kind: Literal["cubic", "quintic", "septic", "sine"] = "cubic"
    q0: float | list[float] | None = Field(default=None, description="start, rad (rest-to-rest kinds)")
    q1: float | list[float] | None = Field(default=None, description="end, rad (rest-to-rest kinds)")
    duration: PositiveFloat | None = Field(default=None, description="s (rest-to-rest kinds)")
    offset: float | list[float] | None = Field(default=None, description="rad (sine)")
    amplitude: float | list[float] | None = Field(default=None, description="rad (sine)")
    frequency: PositiveFloat | None = Field(default=None, description="Hz (sine)")
    phase: float | list[float] | None = Field(default=None, description="rad (sine)")

    @model_validator(mode="before")
    @classmethod
    def _kind_params(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        kind = data.get("kind", "cubic")
        if kind not in REFERENCE_PARAMS:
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

    kind: Literal["none", "constant", "step", "sine"] = "none"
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
    seed: Annotated[int, Field(ge=0)] = 0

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


class FuzzyScaling(_Strict):
    x: PositiveFloat = 1.0
    dx: PositiveFloat = 1.0


class ControllerSpec(_Strict):
    kind: str = Field(description="parts joined by '+': fl, dafc, compensator")
    kp: PerJointPositive = 200.0
    kd: PerJointPositive = 5.0
    k1: PositiveFloat = 5.0
    k2: PositiveFloat = 200.0
    Q: list[list[float]] = [[1.0, 0.0], [0.0, 1.0]]
    gamma: PerJointPositive = 10.0
    alpha: PerJointPositive = 5000.0
    f0: Weights = 0.0
    y0: Weights = 0.0
    sigma: PositiveFloat = 0.3
    sigma_mod: NonNegFloat = Field(default=0.0, description="sigma-modification leak, 1/s (0: paper's law)")
    weight_bound: PositiveFloat = Field(default=float("inf"), description="projection radius of each joint's weights")
    pd_kp: PerJointPositive = Field(default=2000.0, description="PD on motor position, link side, N m/rad")
    pd_kd: PerJointNonNeg = Field(default=100.0, description="PD on motor rate, link side, N m s/rad")
    kv: PerJointNonNeg = Field(default=20.0, description="singular perturbation fast damping, N m s/rad")
    efl_poles: list[float] = Field(default=[-40.0, -40.0, -40.0, -40.0], min_length=4, max_length=4,
                                   description="exact linearisation error poles, 1/s")
    compensator_scale: FuzzyScaling = FuzzyScaling()
    dafc_scale: FuzzyScaling = FuzzyScaling()

    @field_validator("kind")
    @classmethod
    def _known_parts(cls, kind: str) -> str:
        parts = [p.strip() for p in kind.split("+")]
        if not all(p in CONTROLLER_PARTS for p in parts) or len(set(parts)) != len(parts):
            raise ValueError(f"{kind!r} is not valid; join distinct parts from {', '.join(CONTROLLER_PARTS)} "
                             "with '+', e.g. \"fl+compensator\"")
        whole = [p for p in parts if p not in ("compensator",)]
        if len(whole) > 1:
            raise ValueError(f"{kind!r} combines {' and '.join(whole)}, each a complete control law; "
                             "use one of them, optionally + compensator")
        return "+".join(parts)


class SimulationSpec(_Strict):
    engine: Literal["fast", "reference"] = "fast"
    solver: Literal["rk4", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA"] = "rk4"
    dt: PositiveFloat = 1e-3
    t_final: PositiveFloat = 20.0
    output_dt: PositiveFloat | None = None
    control_rate: PositiveFloat | None = Field(default=None, description="Hz; sampled control with ZOH")
    rtol: PositiveFloat = 1e-8
    atol: PositiveFloat = 1e-10
    max_step: PositiveFloat = 1e-3
    max_state: PositiveFloat = 1e4


class Scenario(_Strict):
    """A validated, immutable scenario. ``model_dump()`` gives the resolved dictionary."""

    name: str
    description: str = ""
    provenance: dict[str, Any] = {}
    arm: ArmSpec = ArmSpec()
    drive: DriveSpec
    initial: InitialSpec = InitialSpec()
    reference: ReferenceSpec = ReferenceSpec()
    controller: ControllerSpec
    simulation: SimulationSpec = SimulationSpec()
    model_error: ModelErrorSpec = ModelErrorSpec()
    payload: PayloadSpec = PayloadSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    noise: NoiseSpec = NoiseSpec()
    actuator: ActuatorSpec = ActuatorSpec()


_SECTIONS = {"arm": ArmSpec, "drive": DriveSpec, "initial": InitialSpec, "reference": ReferenceSpec,
             "controller": ControllerSpec, "simulation": SimulationSpec,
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
        if not path.is_file():
            raise InputError("scenario", f"file {str(path)!r} not found")
        text, origin = path.read_text(), str(path)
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


def parse_assignment(item: str) -> tuple[str, Any]:
    """Split ``key=value`` from the command line."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise InputError("--set", f"expected key=value (e.g. drive.K=1e5), got {item!r}")
    return key.strip(), parse_value(value.strip())


def _expand_arm(raw: dict) -> None:
    arm = raw.setdefault("arm", {})
    if isinstance(arm, dict) and arm.get("links") is None:
        preset = arm.setdefault("preset", "paper")  # no links and no preset: the paper's arm
        rigid = _preset_arm(preset)
        if rigid is not None:
            arm["links"] = [_link_dict(ln) for ln in rigid.links]
            arm.setdefault("gravity", rigid.gravity.tolist())


def _apply(raw: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    if parts[:2] == ["arm", "links"]:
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
        return InputError(loc, "is required")
    got = err.get("input")
    got_text = "" if isinstance(got, dict) else f" (got {got!r})"
    return InputError(loc, f"{err['msg']}{got_text}")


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
        Validated and resolved (the arm's links are filled in from its preset).
    """
    raw, _ = _read(name_or_path)
    raw.setdefault("name", Path(str(name_or_path)).stem)
    return validate_raw(raw, overrides)


def validate_raw(raw: dict, overrides: dict[str, Any] | None = None) -> Scenario:
    """Apply overrides to a raw scenario dictionary, validate it and check every value is used."""
    raw = copy.deepcopy(raw)
    overrides = overrides or {}
    before = _unused_for(raw.get("controller", {}).get("kind", ""), raw.get("simulation", {}).get("solver", "rk4"))
    for key, value in overrides.items():
        _apply(raw, key, parse_value(value) if isinstance(value, str) else value)
    _expand_arm(raw)
    try:
        scenario = Scenario.model_validate(raw)
    except ValidationError as exc:
        raise _format_error(exc) from None
    _check_used(scenario, set(overrides), before)
    from .build import build

    build(scenario)  # model-level checks: inertia definiteness, per-joint sizes
    return scenario


def _controller_parts(scenario: Scenario) -> list[str]:
    return [p.strip() for p in scenario.controller.kind.split("+")]


def _unused_for(kind: str, solver: str) -> set[str]:
    parts = {p.strip() for p in str(kind).split("+")}
    out = {f"controller.{k}" for k, users in CONTROLLER_KEY_PARTS.items() if not users & parts}
    if solver == "rk4":
        out |= {f"simulation.{k}" for k in ADAPTIVE_ONLY}
    return out


def unused_keys(scenario: Scenario) -> list[str]:
    """Dotted keys that the scenario's controller kind or solver does not use."""
    return sorted(_unused_for(scenario.controller.kind, scenario.simulation.solver))


def _check_used(scenario: Scenario, overridden: set[str], unused_before: set[str]) -> None:
    """Refuse values the run would ignore (nothing a user asks for is silently dropped).

    A key the file sets is refused if its own controller kind or solver never uses it, or if an
    override sets it; a key that only an override of ``controller.kind`` or
    ``simulation.solver`` made unused is dropped (the resolved scenario no longer lists it).
    """
    given = {f"controller.{k}" for k in scenario.controller.model_fields_set}
    given |= {f"simulation.{k}" for k in scenario.simulation.model_fields_set}
    for key in unused_keys(scenario):
        if key in overridden or (key in given and key in unused_before):
            section, name = key.split(".")
            if section == "controller":
                users = " or ".join(sorted(CONTROLLER_KEY_PARTS[name]))
                raise InputError(key, f"is used only by the {users} part, and controller.kind is "
                                      f"{scenario.controller.kind!r}; remove it or add that part")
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


def _link_dict(link) -> dict:
    return {"d": link.d, "a": link.a, "alpha": link.alpha, "mass": link.mass, "com": link.com.tolist(),
            "inertia": np.diag(link.inertia).tolist() if np.allclose(link.inertia, np.diag(np.diag(link.inertia)))
            else link.inertia.tolist(), "offset": link.offset}


def _preset_arm(preset: str | None):
    from . import presets

    table = {"paper": presets.paper_rigid_arm, "planar-two-link": presets.planar_two_link,
             "puma560-3links": presets.puma560_three_links}
    if preset is None:
        return None
    if preset not in table:
        raise InputError("arm.preset", f"unknown preset {preset!r}; choose one of {', '.join(table)}")
    return table[preset]()
