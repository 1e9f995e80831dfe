"""flexjoint: modelling, simulation and control of flexible-joint robot manipulators.

The package is cut into layers, each a subpackage that imports only the ones below it
(docs/architecture.md; ``tests/test_imports.py`` holds the rule):

- :mod:`flexjoint.util`: errors, atomic writes, folder guards, the C compiler, numba's cache;
- :mod:`flexjoint.model`: the rigid arm, its file formats (URDF, MJCF), its dynamics and the
  flexible-joint plant, references and conditions;
- :mod:`flexjoint.control`: the controllers, one module each, and the fuzzy system;
- :mod:`flexjoint.results`: the response object of a run, its metrics, figures, animation and
  browser view;
- :mod:`flexjoint.engine`: the compiled loops (tracing, the C and numba backends, SIMD lanes);
- :mod:`flexjoint.scenario`: the TOML schema, building a scenario's objects, ``simulate``,
  batches and run folders;
- :mod:`flexjoint.studies` (compare, dt studies, sweeps, tuning, the fair comparison,
  identification, the paper's reproduction) and :mod:`flexjoint.export` (C and FMU);
- :mod:`flexjoint.cli`: the ``flexjoint`` command.

The public surface, importable from here:

- :func:`load_scenario`, :func:`simulate` and :class:`SimulationResult`;
- :mod:`flexjoint.dynamics` (M, C, g, RNEA, forward dynamics) and :mod:`flexjoint.presets`
  (the modules :mod:`flexjoint.model.dynamics` and :mod:`flexjoint.model.presets`);
- :mod:`flexjoint.control` (feedback linearisation, the adaptive fuzzy compensator, the
  decentralized adaptive fuzzy controller, the baselines PD + gravity, singular perturbation and
  exact linearisation, and their composition with ``+``);
- :mod:`flexjoint.model.conditions` (disturbance, measurement noise, torque saturation) and
  :mod:`flexjoint.studies.compare` (controllers x conditions);
- ``flexjoint.plant``, ``flexjoint.fuzzy``, ``flexjoint.metrics`` (the modules
  :mod:`flexjoint.model.plant`, :mod:`flexjoint.control.fuzzy`, :mod:`flexjoint.results.metrics`);
- :func:`linearize` (the plant about an equilibrium as a python-control ``StateSpace``),
  :func:`tune`, :func:`identify`, :func:`excite`, :func:`load_urdf` and :mod:`flexjoint.export`.

Importing the package is cheap: every public name is imported on first access (PEP 562 module
``__getattr__``), so ``flexjoint --help`` does not load NumPy, SciPy, numba or pydantic. The
numba cache guard (:mod:`flexjoint.util.numba_cache`) is therefore not installed here: each module
that defines compiled functions imports it first itself.
"""

import importlib as _importlib

__version__ = "0.1.0"

__all__ = [
    "control", "dynamics", "fuzzy", "metrics", "plant", "presets", "simulate", "simulate_closed_loop",
    "load_scenario", "list_scenarios", "Scenario", "SimulationResult", "RK4", "Adaptive", "Link",
    "RigidArm", "Drive", "FlexibleArm", "Cubic", "Quintic", "Septic",
    "Sinusoid", "make_reference", "FlexjointError", "InputError", "build", "Joint", "modified_dh", "load_urdf",
    "linearize", "tune", "Fourier", "identify", "excite",
]

#: Public name -> the module (relative) it comes from.
_ORIGIN = {
    "simulate": ".scenario.api", "tune": ".studies.tune",
    "build": ".scenario.build",
    "FlexjointError": ".util.errors", "InputError": ".util.errors",
    "Drive": ".model.arm", "FlexibleArm": ".model.arm", "Link": ".model.arm", "RigidArm": ".model.arm",
    "Joint": ".model.arm", "modified_dh": ".model.arm", "load_urdf": ".model.urdf", "linearize": ".model.linear",
    "Cubic": ".model.reference", "Quintic": ".model.reference", "Septic": ".model.reference",
    "Sinusoid": ".model.reference", "make_reference": ".model.reference", "Fourier": ".model.reference",
    "identify": ".studies.identification", "excite": ".studies.identification",
    "SimulationResult": ".results.response",
    "Scenario": ".scenario.schema", "list_scenarios": ".scenario.schema", "load_scenario": ".scenario.schema",
    "RK4": ".engine.simulate", "Adaptive": ".engine.simulate", "simulate_closed_loop": ".engine.simulate",
}
#: Public modules reached as attributes of the package (``flexjoint.dynamics.mass_and_bias``), by
#: the short names they had before the layers.
_MODULES = {
    "dynamics": ".model.dynamics", "presets": ".model.presets", "plant": ".model.plant",
    "fuzzy": ".control.fuzzy", "metrics": ".results.metrics",
}


def __getattr__(name: str):
    if name.startswith("__"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    if name in _ORIGIN:
        value = getattr(_importlib.import_module(_ORIGIN[name], __name__), name)
    elif name in _MODULES:
        value = _importlib.import_module(_MODULES[name], __name__)
    else:
        try:
            value = _importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise  # the subpackage exists but something it imports does not
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    globals()[name] = value  # later look-ups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
