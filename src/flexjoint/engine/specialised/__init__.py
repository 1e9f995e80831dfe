"""Per-structure compiled loops, generated from the one definition of each law.

A run's pieces (controller parts, reference, conditions, plant) each define their equations once,
as a law written with NumPy (:mod:`flexjoint.control.law`). :mod:`.assemble` traces them
(:mod:`.trace`) into the statements of one right-hand side, for a plan's *structure*: its laws,
its parameter layout (:mod:`.layout`), its state size, and the zero patterns of its arms. The
statements are compiled one of two ways (the *backend*, :func:`backend`):

- ``c``: printed as C (:mod:`.csource`, around the engine of :mod:`.ctemplates`) and compiled by
  the system C compiler into a shared library, called through ctypes (:mod:`.cmodule`): about a
  second for a new structure;
- ``numba``: printed as a Python module (:mod:`.source`, with the templates of
  :mod:`flexjoint.engine.fused`) that numba compiles: 10-60 s; where there is no C compiler.

Two variants of the dynamics:

- ``specialised``: D and h in closed form (:mod:`flexjoint.model.closed_form`), unrolled, for arms of
  at most :data:`MAX_JOINTS` joints whose joint frames rotate by signed axis permutations (DH
  twists multiples of pi/2), laws without Taylor-mode dynamics;
- ``general``: any arm; in C the Newton-Euler kernel traced into the statements, its exact zeros
  and ones folded (:mod:`.inline`; the same roundings as the compiled kernel), for numba calls of
  the compiled kernel.

C code runs every batch in SIMD lanes (:mod:`.lanes`), numba code those of specialised code.
Parameters stay data: a module serves every parameter set of its structure, so a batch of
perturbed variants compiles once. Compiled code lives in :func:`cache_dir`, named by a hash of
what it is made of (:mod:`.store`); the cache is imported and loaded as code: it must not be
writable by others.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from .assemble import Plan, plan, statements, with_tau_max  # noqa: F401  (the package's surface)
from .lanes import LANES  # noqa: F401  (engine.run_batch reads it here)
from .store import cache_dir, notice  # noqa: F401

#: Largest arm specialised: generating the closed form costs about 1 s at 3 joints, 20 s at 4.
MAX_JOINTS = 3
_FORMAT = 8  # bump when the generated numba code changes in a way its text and stamp do not show
_loaded: dict = {}
_failed: set = set()


def mode() -> str:
    """``$FLEXJOINT_SPECIALISE``: ``auto`` (the default) or ``always`` (specialised code wherever
    it can serve a structure), or ``never`` (general code)."""
    value = os.environ.get("FLEXJOINT_SPECIALISE", "auto").strip().lower() or "auto"
    if value not in ("auto", "always", "never"):
        from ...util.errors import InputError

        raise InputError("FLEXJOINT_SPECIALISE", f"must be auto, always or never, got {value!r}")
    return value


def backend() -> str:
    """``$FLEXJOINT_BACKEND``: ``auto`` (the default: ``c`` where a C compiler is found, else
    ``numba``), ``c`` or ``numba``."""
    from .cmodule import available

    value = os.environ.get("FLEXJOINT_BACKEND", "auto").strip().lower() or "auto"
    if value not in ("auto", "c", "numba"):
        from ...util.errors import InputError

        raise InputError("FLEXJOINT_BACKEND", f"must be auto, c or numba, got {value!r}")
    if value == "c" and not available():
        from ...util.errors import InputError

        raise InputError("FLEXJOINT_BACKEND", "is c, but no C compiler (cc, gcc or clang, or $CC) was found; "
                                              "install one or set FLEXJOINT_BACKEND=numba")
    if value == "auto":
        return "c" if available() else "numba"
    return value


def _snapped(key: tuple, n: int) -> bool:
    # every DH twist a multiple of pi/2: the closed form stays short (a general twist makes
    # sympy's expansion minutes long and the code long)
    return all(key[16 * i + 4 * r + c] is not None for i in range(n) for r in range(3) for c in range(3))


def structure(p: Plan, variant: str, pf: np.ndarray | None = None) -> tuple | None:
    """The structure key of plan ``p`` for ``variant`` (what its generated code depends on), or
    None if the variant cannot serve it (closed form: too many joints, a twist that is not a
    multiple of pi/2, a law without a closed form). The laws' switched-off terms
    (:meth:`Plan.switch_pattern`) are part of it."""
    if variant == "general":
        return ("general", p.identity(), p.switch_pattern(pf))
    if p.n > MAX_JOINTS or not p.specialisable:
        return None
    patterns = p.patterns(pf)
    if not all(_snapped(k, p.n) for k in patterns):
        return None
    return ("specialised", p.identity(), patterns, p.switch_pattern(pf))


def variant(p: Plan, pf: np.ndarray | None = None, key: tuple | None = None) -> str:
    """Which code runs plan ``p``: ``"specialised"`` wherever it can serve the structure (unless
    ``FLEXJOINT_SPECIALISE=never``), else ``"general"``. The choice depends on the structure
    alone, not on the run's length, the batch it is in or what is cached, so a run gives the same
    numbers alone and in any batch."""
    key = structure(p, "specialised", pf) if key is None else key
    if mode() == "never" or key is None or key in _failed:
        return "general"
    return "specialised"


def code_key(p: Plan, pf: np.ndarray | None = None) -> tuple:
    """(backend, variant, structure) of the code that runs plan ``p`` with parameters ``pf``:
    rows of a batch with equal keys share their code. C general code depends on which entries of
    the arms are exactly 0 or +-1 too (:meth:`Plan.exact_patterns`). C that failed to compile (:func:`discard`) leaves the same variant to numba."""
    spec = structure(p, "specialised", pf)
    c = backend() == "c"
    if variant(p, pf, spec) == "specialised":
        key = ("c", "specialised", spec)
        return key if c and key not in _failed else ("numba", "specialised", spec)
    key = ("c", "general", ("general-c", p.identity(), p.exact_patterns(pf), p.switch_pattern(pf)))
    return key if c and key not in _failed else ("numba", "general", structure(p, "general", pf))


def _stamp() -> str:
    """The sources numba-generated code runs besides its own text: the compiled flexjoint
    modules it imports (fused, jets, kernels) and what they import
    (:func:`flexjoint.util.numba_cache.source_stamp`, once per process)."""
    from ...util.numba_cache import PACKAGE_DIR, _process_stamp

    return _process_stamp(PACKAGE_DIR)


def needs_compile(module, function: str) -> bool:
    """Whether ``module.function`` has no compiled code yet (numba: none cached)."""
    from .cmodule import CModule

    if isinstance(module, CModule):
        return not module.ready(function)
    folder = Path(module.__file__).parent / "__pycache__"
    return not any(folder.glob(f"{module.__name__}.{function}-*.nbi"))


_ready: set = set()


def compiled(module, function: str, what: str):
    """``module.function``, announcing its compilation first if it has no compiled code yet (C
    code announces itself as it compiles, with an estimate of how long)."""
    key = (module.__name__, function)
    if key not in _ready:
        if not hasattr(module, "ready") and needs_compile(module, function):
            estimate = "10-20 s" if function == "_loop" else "15-30 s"
            notice(f"compiling {what} ({module.CODE} code, numba, {function}, {module.LINES} lines: about {estimate}; "
                   "first run only)")
        _ready.add(key)
    return getattr(module, function)


def _input_error(exc) -> Exception:
    from ...util.errors import InputError

    return InputError("controller.kind", f"a law cannot be compiled: {exc}; change it (docs/custom-controllers.md) "
                                         "or run it in the Python loop with simulation.engine = \"reference\"")


_checked: set = set()


def check(p: Plan) -> None:
    """Trace the plan's laws once (general code, nothing compiled) so that a law that cannot
    compile fails now, with its file and line, rather than when it would run."""
    from .trace import TraceError

    key = p.identity()
    if key in _checked:
        return
    try:
        statements(p, "general")
    except TraceError as exc:
        raise _input_error(exc) from None
    _checked.add(key)


def _laws(p: Plan) -> str:
    """The parts' laws as the notices name them: a law's ``label`` if it has one, else its name."""
    return " + ".join(getattr(cp.law, "label", None) or getattr(cp.law, "__qualname__", "?") for cp in p.parts)


def module_for(p: Plan, variant_: str, pf: np.ndarray | None = None, key: tuple | None = None):
    """The compiled module of plan ``p``'s structure for ``variant_`` on the numba backend
    (generated, written and imported on first use), or None if the variant cannot serve it or the
    cache cannot be written. :func:`code` chooses the backend."""
    key = structure(p, variant_, pf) if key is None else key
    if key is None:
        return None
    return _module(p, ("numba", variant_, key), pf)


def code(p: Plan, pf: np.ndarray | None = None):
    """(module, variant, key) of the code that runs plan ``p`` (:func:`code_key`); where the chosen
    code cannot be made (a law the closed form or C cannot serve), the next choice. The module is
    None if no code can be written (an unwritable cache)."""
    tried = set()
    while True:
        key = code_key(p, pf)
        module = None if key in tried else _module(p, key, pf)
        if module is not None or key in _loaded or key in tried:
            return module, key[1], key
        tried.add(key)


def name(p: Plan, backend_: str, variant_: str, pf: np.ndarray | None = None) -> str | None:
    """The name of plan ``p``'s code on ``backend_`` for ``variant_`` (its text is generated and
    written, nothing is compiled), or None where the variant cannot serve the plan."""
    spec = structure(p, variant_, pf)
    if spec is None:
        return None
    if backend_ == "c" and variant_ == "general":
        spec = ("general-c", p.identity(), p.exact_patterns(pf), p.switch_pattern(pf))
    module = _module(p, (backend_, variant_, spec), pf)
    return None if module is None else module.__name__


def discard(key: tuple) -> None:
    """Never use the code of ``key`` again in this process (its C failed to compile)."""
    _failed.add(key)
    _loaded.pop(key, None)


def _module(p: Plan, key: tuple, pf):
    from .context import NotSpecialisable
    from .trace import TraceError

    if key in _loaded:
        return _loaded[key]
    back, variant_, structure_ = key
    dynamics = None
    if back == "c" and variant_ == "general":
        from .inline import InlineKernel

        offsets = [p.layout.offset(a) for a in p.arms]
        patterns = dict(zip(offsets, structure_[2]))
        dynamics = lambda tr, n: InlineKernel(tr, n, patterns)  # noqa: E731
    try:
        st = statements(p, "general" if back == "numba" and variant_ == "general" else variant_, pf,
                        dynamics=dynamics)
    except NotSpecialisable:  # a law the closed form cannot serve: general code, on any backend
        _failed.add(structure_ if variant_ == "specialised" else key)
        return None
    except TraceError as exc:
        raise _input_error(exc) from None
    description = f"structure: {variant_}, n = {p.n}, laws {_laws(p)}"
    try:
        module = _c_module(st, variant_, description, p) if back == "c" else _numba_module(st, variant_, description)
    except OSError as exc:
        warnings.warn(f"flexjoint: cannot write compiled code to {cache_dir()} ({exc}); set "
                      "FLEXJOINT_CACHE_DIR to a writable folder.", RuntimeWarning, stacklevel=3)
        module = None
    _loaded[key] = module
    return module


def _c_module(st: dict, variant_: str, description: str, p: Plan):
    from . import csource
    from .cmodule import CModule
    from .store import digest

    units = {"_loop": csource.scalar(st, description), "_batch_lanes": csource.lanes(st, description)}
    name = "flexjoint_c_" + digest(units["_loop"], units["_batch_lanes"])[:20]
    cache_dir().mkdir(parents=True, exist_ok=True)
    return CModule(name, variant_, st, units, f"{_laws(p)} ({variant_} code, n = {p.n})")


def _numba_module(st: dict, variant_: str, description: str):
    from ...util.atomic import write_text_atomic
    from .source import source
    from .store import digest

    stamp = _stamp()
    text = source(st, description, stamp)
    name = "flexjoint_specialised_" + digest(repr(_FORMAT), stamp, text)[:20]
    path = cache_dir() / f"{name}.py"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, text)
    known = sys.modules.get(name)
    if known is not None and getattr(known, "__file__", None) == str(path):
        return known
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    module.LINES = text.count("\n")
    return module
