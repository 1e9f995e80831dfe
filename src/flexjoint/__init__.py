"""flexjoint: modelling, simulation and control of flexible-joint robot manipulators.

The public surface:

- :func:`load_scenario`, :func:`simulate` and :class:`SimulationResult`;
- :mod:`flexjoint.dynamics` (M, C, g, RNEA, forward dynamics) and :mod:`flexjoint.presets`;
- :mod:`flexjoint.control` (feedback linearisation, the adaptive fuzzy compensator, the
  decentralized adaptive fuzzy controller, the baselines PD + gravity, singular perturbation and
  exact linearisation, and their composition with ``+``);
- :mod:`flexjoint.conditions` (disturbance, measurement noise, torque saturation) and
  :mod:`flexjoint.compare` (controllers x conditions);
- :mod:`flexjoint.plant`, :mod:`flexjoint.fuzzy`, :mod:`flexjoint.metrics`, :mod:`flexjoint.plots`;
- :func:`linearize` (the plant about an equilibrium as a python-control ``StateSpace``).

Importing the package is cheap: every public name, and every submodule, is imported on first
access (PEP 562 module ``__getattr__``), so ``flexjoint --help`` does not load NumPy, SciPy,
numba or pydantic. The numba cache guard (:mod:`flexjoint._numba_cache`) is therefore not
installed here: each module that defines compiled functions imports it first itself.
"""

import importlib as _importlib
import sys as _sys
import types as _types

__version__ = "0.1.0"

__all__ = [
    "control", "dynamics", "fuzzy", "metrics", "plant", "presets", "simulate", "simulate_closed_loop",
    "load_scenario", "list_scenarios", "Scenario", "SimulationResult", "RK4", "Adaptive", "Link",
    "RigidArm", "Drive", "FlexibleArm", "Cubic", "Quintic", "Septic",
    "Sinusoid", "make_reference", "FlexjointError", "InputError", "build", "Joint", "modified_dh", "load_urdf",
    "linearize", "tune", "Fourier", "identify", "excite",
]

#: Public name -> the submodule (relative) it comes from; names absent here are submodules.
_ORIGIN = {
    "simulate": ".api", "tune": ".tune",
    "build": ".build",
    "FlexjointError": ".errors", "InputError": ".errors",
    "Drive": ".model", "FlexibleArm": ".model", "Link": ".model", "RigidArm": ".model", "Joint": ".model",
    "modified_dh": ".model", "load_urdf": ".urdf", "linearize": ".linear",
    "Cubic": ".reference", "Quintic": ".reference", "Septic": ".reference", "Sinusoid": ".reference",
    "make_reference": ".reference", "Fourier": ".reference",
    "identify": ".identification", "excite": ".identification",
    "SimulationResult": ".results",
    "Scenario": ".scenario", "list_scenarios": ".scenario", "load_scenario": ".scenario",
    "RK4": ".simulate", "Adaptive": ".simulate", "simulate_closed_loop": ".simulate",
}
#: Public functions named like a submodule: ``flexjoint.simulate`` is :func:`flexjoint.api.simulate`,
#: ``flexjoint.build`` is :func:`flexjoint.build.build` and ``flexjoint.tune`` :func:`flexjoint.tune.tune`, whether or not the submodules
#: ``flexjoint.simulate`` / ``flexjoint.build`` have been imported (as with the eager imports of old).
_SHADOWED = frozenset({"simulate", "build", "tune"})


def __getattr__(name: str):
    if name.startswith("__"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    origin = _ORIGIN.get(name)
    if origin is not None:
        value = getattr(_importlib.import_module(origin, __name__), name)
    else:
        try:
            value = _importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise  # the submodule exists but something it imports does not
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    globals()[name] = value  # later look-ups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(_types.ModuleType):
    """The package module's type: importing the submodule ``flexjoint.simulate`` (or ``build``)
    does not rebind the package attribute of that name, which stays the public function."""

    def __setattr__(self, name, value):
        if (name in _SHADOWED and isinstance(value, _types.ModuleType)
                and value.__name__ == f"{__name__}.{name}"):
            return
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package
