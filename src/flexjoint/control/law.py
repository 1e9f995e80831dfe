"""The law protocol: one definition of a control law for every compiled form.

A controller part is a class with

- ``kind``, the name ``controller.kind`` uses, and ``Params``, a pydantic model of its scenario
  keys (:class:`LawParams`; unknown keys are errors, values are validated);
- ``law(self, t, y, ref, p, m, z)``, its equations, written with NumPy in the subset that
  traces (docs/custom-controllers.md): ``y`` the measured state (:class:`Measurement`),
  ``ref`` the reference (``ref.q`` ... ``ref.d4q``), ``p`` the parameters by name, ``m`` the
  controller's model of the arm (:class:`NumpyModel`'s interface), ``z`` the adaptive state.
  It returns the motor torque u (n,), or ``(u, dz)`` with a state.

The engine traces ``law`` into the generated loops (general code, specialised code, SIMD lanes:
:mod:`flexjoint.engine.specialised`); the same function runs on NumPy arrays in the Python loop. The
built-in laws also carry a separate, hand-written NumPy implementation (their ``__call__``),
which the tests hold the compiled forms to.
"""

from __future__ import annotations

import hashlib
import inspect
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated, Any, Callable, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..util.errors import InputError
from ..model.arm import FlexibleArm
from .base import Composable, Measurement

#: Marks a field given per joint (a number for every joint, or one per joint).
PER_JOINT = "per-joint"
PerJoint = Annotated[float | list[float], PER_JOINT]
PerJointPositive = Annotated[Annotated[float, Field(gt=0)] | list[Annotated[float, Field(gt=0)]], PER_JOINT]
PerJointNonNeg = Annotated[Annotated[float, Field(ge=0)] | list[Annotated[float, Field(ge=0)]], PER_JOINT]


class LawParams(BaseModel):
    """Base of a law's parameter model: strict keys, immutable values."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


@dataclass(frozen=True)
class CompiledPart:
    """What the engine needs of one controller part: its law, its parameter values by name, the
    model its dynamics calls use, and its state size.

    ``switches`` names values whose exact 0 or +-inf turns a term of the law off (a leak rate
    of 0, a bound of inf): where a run's value is one of those, the compiled loop traces it as
    that number, so the term folds away, and the value is part of the code's structure (a batch
    that mixes on and off compiles both). Any other value is a parameter like the rest.
    """

    law: Callable
    values: dict
    model: FlexibleArm | None
    state_size: int
    specialisable: bool = True
    wraps: bool = False  # an output stage: its law takes the sum of the parts before it, u_in
    switches: tuple = ()


class NumpyModel:
    """The controller's model as a law sees it when run on numbers (the traced twin is
    :class:`flexjoint.engine.specialised.context.TracedModel`)."""

    def __init__(self, model: FlexibleArm):
        from ..model.kernels import mass_and_bias

        self._arm = model
        self._terms = mass_and_bias
        d = model.drive
        self.n, self.r, self.J, self.B, self.K = model.n, d.r, d.J, d.B, d.K
        self.electric = SimpleNamespace(R=d.R, L=d.L, kb=d.kb, km=d.km) if d.electric else None
        self.friction = SimpleNamespace(Fc=d.Fc, friction_velocity=d.friction_velocity) if d.coulomb else None

    def mass_bias(self, q, dq):
        """(D(q), h(q, q') = C q' + G), eq. (1)."""
        return self._terms(self._arm.rigid, np.asarray(q, float), np.asarray(dq, float))

    def mass_matrix(self, q):
        return self.mass_bias(q, np.zeros(self.n))[0]

    def bias(self, q, dq):
        return self.mass_bias(q, dq)[1]

    def gravity(self, q):
        return self.mass_bias(q, np.zeros(self.n))[1]

    def solve(self, a, b):
        return np.linalg.solve(np.asarray(a, float), np.asarray(b, float))

    def inverse_dynamics_jet(self, qj, dqj, ddqj):
        from ..model.jets import inverse_dynamics_jet

        return inverse_dynamics_jet(self._arm, np.asarray(qj, float), np.asarray(dqj, float), np.asarray(ddqj, float))


def link_motion(m, y: Measurement):
    """(D, link acceleration, link jerk) from the measured state through the model ``m``: eq. (4),
    D q'' = K (r theta - q) - h, and its time derivative, D q^(3) = K (r theta' - q') - a1, with
    a1 the rate of the inverse dynamics at fixed q'' (Taylor-mode RNEA). For the laws that need
    both without measuring them (exact linearisation, passivity-based)."""
    phi, dphi = m.r * y.theta, m.r * y.dtheta
    mass, bias = m.mass_bias(y.q, y.dq)
    ddq = m.solve(mass, m.K * (phi - y.q) - bias)
    zero = np.zeros_like(ddq)
    a1 = m.inverse_dynamics_jet(np.stack([y.q, y.dq]), np.stack([y.dq, ddq]), np.stack([ddq, zero]))[1]
    return mass, ddq, m.solve(mass, m.K * (dphi - y.dq) - a1)


def is_per_joint(params: type[BaseModel], name: str) -> bool:
    return PER_JOINT in params.model_fields[name].metadata


def per_joint_values(params: BaseModel, n: int, prefix: str = "controller") -> dict[str, np.ndarray]:
    """The fields of a validated parameter model as arrays: per-joint fields broadcast to (n,)."""
    out = {}
    for name in type(params).model_fields:
        value = getattr(params, name)
        if name == "kind" or isinstance(value, (str, BaseModel)) or value is None:
            continue
        arr = np.array(value, dtype=float)
        if is_per_joint(type(params), name):
            arr = arr.reshape(-1)
            if arr.size not in (1, n):
                raise InputError(f"{prefix}.{name}", f"needs 1 or {n} values (one per joint), got {arr.size}")
            arr = np.broadcast_to(arr, (n,)).copy()
        out[name] = arr
    return out


@lru_cache(maxsize=None)
def _file_digest(path: str, mtime: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


#: Module names of users' law files (``control.registry``): ``<prefix><path hash>_<stem>``.
USER_MODULE_PREFIX = "flexjoint_user_"


def _module_identity(module: str | None) -> str:
    # a user's file counts by its name and source, not by where it lies
    module = str(module)
    if module.startswith(USER_MODULE_PREFIX):
        return "user:" + module[len(USER_MODULE_PREFIX):].partition("_")[2]
    return module


def _source_digest(fn, owner) -> str:
    """The hash of the source a law is compiled from: its file's, or, for a law defined where no
    file holds it (a notebook cell, ``exec``), its class's source text, else its code object's."""
    path = inspect.getsourcefile(fn) or "?"
    try:
        st = Path(path).stat()
        return _file_digest(path, st.st_mtime_ns, st.st_size)
    except OSError:
        pass
    try:
        text = inspect.getsource(type(owner) if owner is not None else fn).encode()
    except (OSError, TypeError):
        import marshal

        text = marshal.dumps(fn.__code__)
    return "src-" + hashlib.sha256(text).hexdigest()[:16]


def law_identity(law: Callable) -> str:
    """A law's class and name and the hash of its source (:func:`_source_digest`: an edit, or
    another class whose constants the law reads, gives another compiled module). The same in
    every process: it names the compiled module of each structure."""
    fn = getattr(law, "__func__", law)
    owner = getattr(law, "__self__", None)
    name = f"{_module_identity(type(owner).__module__)}.{type(owner).__qualname__}.{fn.__name__}" \
        if owner is not None else f"{_module_identity(fn.__module__)}.{fn.__qualname__}"
    return f"{name}@{_source_digest(fn, owner)}"


class Law(Composable):
    """Base class of a controller part defined once (see the module docstring).

    A subclass sets ``kind`` and ``Params`` and defines ``law``; it may declare adaptive state
    with ``state = {"name": entries per joint}`` and its initial value with
    :meth:`initial_state`, and add derived parameters with :meth:`prepare`. It is built as
    ``MyLaw(model, **params)`` and composes with ``+``.
    """

    kind: ClassVar[str] = ""
    Params: ClassVar[type[LawParams]] = LawParams
    #: adaptive state: name -> entries per joint (named ``{name}_{joint}_{entry}`` in outputs)
    state: ClassVar[dict[str, int]] = {}
    #: a complete control law (False: an add-on such as the compensator, summed with one)
    complete: ClassVar[bool] = True
    #: False when the law needs what closed-form code lacks (Taylor-mode dynamics)
    specialisable: ClassVar[bool] = True
    decentralized: ClassVar[bool] = False
    #: what the law outputs: "torque" (motor torque, N m) or "voltage" (an electric drive's
    #: motor voltage, V)
    output: ClassVar[str] = "torque"
    #: an output stage (e.g. a current loop): its ``law`` takes one more argument, ``u_in``, the
    #: sum of the parts before it, and its output replaces that sum instead of adding to it
    wraps: ClassVar[bool] = False

    def __init__(self, model: FlexibleArm, **params: Any):
        try:
            validated = self.Params(**params)
        except ValidationError as exc:
            err = exc.errors()[0]
            field = ".".join(str(p) for p in err["loc"] if isinstance(p, str)) or "?"
            raise InputError(f"controller.{field}", err["msg"]) from None
        self.model = model
        self.params = validated
        self._values = {**per_joint_values(validated, model.n), **self.prepare(validated, model)}

    @classmethod
    def from_params(cls, params: BaseModel, model: FlexibleArm, engine: str = "fast") -> "Law":
        """The part configured by a scenario's (merged) controller table."""
        own = {k: getattr(params, k) for k in cls.Params.model_fields if k in type(params).model_fields}
        return cls(model, **own)

    def prepare(self, params: LawParams, model: FlexibleArm) -> dict[str, np.ndarray]:
        """Derived parameters (computed once, in NumPy) added to ``p``; none by default."""
        return {}

    def initial_state(self) -> dict[str, np.ndarray]:
        """Initial value of each state, shape (n, entries); zeros by default."""
        return {}

    def law(self, t, y, ref, p, m, z):  # pragma: no cover - every subclass defines it
        raise NotImplementedError(f"{type(self).__name__} defines no law")

    # the Controller protocol ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.kind or type(self).__name__

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def state_size(self) -> int:
        return self.n * sum(self.state.values())

    def init(self) -> np.ndarray:
        given = self.initial_state()
        parts = [np.broadcast_to(np.asarray(given.get(k, 0.0), dtype=float), (self.n, size)).ravel()
                 for k, size in self.state.items()]
        return np.concatenate(parts) if parts else np.zeros(0)

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        out, start = {}, 0
        for k, size in self.state.items():
            out[k] = z[..., start:start + self.n * size].reshape(z.shape[:-1] + (self.n, size))
            start += self.n * size
        return out

    def __call__(self, t, y: Measurement, ref, z, u_in=None):
        """The law on NumPy arrays (the Python loop); ``u_in`` for an output stage."""
        args = (u_in,) if self.wraps else ()
        out = self.law(t, y, ref, SimpleNamespace(**self._values), NumpyModel(self.model), z, *args)
        u, dz = (out if isinstance(out, tuple) else (out, np.zeros(0)))
        return np.asarray(u, dtype=float).reshape(self.n), np.asarray(dz, dtype=float).reshape(-1)

    def compiled_part(self) -> CompiledPart:
        return CompiledPart(self.law, dict(self._values), self.model, self.state_size, self.specialisable, self.wraps)


class ModelBasedLaw(Law):
    """Base of the state-free, model-based laws (eq. 17 and the baselines): no adaptive state,
    joint count from ``self.model``, and a torque that couples joints through the model."""

    state_size = 0
    decentralized = False

    @property
    def n(self) -> int:
        return self.model.n

    def init(self) -> np.ndarray:
        return np.zeros(0)

    def unpack(self, z: np.ndarray) -> dict[str, np.ndarray]:
        return {}
