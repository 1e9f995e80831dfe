"""Per-structure compiled loops: the closed loop of :mod:`flexjoint.fused` as straight-line code.

:mod:`flexjoint.fused` runs any plan through one general loop that reads sizes, part codes and
offsets from ``pi`` at run time and computes D(q), h with a general Newton-Euler kernel. For a
plan whose pieces it knows, this module writes a Python module specialised to that plan's
*structure* (``pi`` and the zero patterns of the packed arms, :func:`flexjoint.closed_form.pattern`):
the right-hand side unrolled over the joints, with local variables instead of a workspace,
D and h in closed form (:mod:`flexjoint.closed_form`), and the parameter-only values (the closed
form's coefficients, reciprocals of parameters) computed once per run (:mod:`.rhs`). For a single
run, the RK4 loop and the batch driver are those of :mod:`flexjoint.fused`, copied in unchanged,
so both paths step, record and stop alike. A batch of at least :data:`.lanes.LANES` runs goes
through the same statements over a lane axis, 8 runs per SIMD group (:mod:`.lanes`).

Parameters stay data: a module serves every parameter set of its structure (masses, inertias,
lengths, stiffnesses, gains), so a batch of perturbed variants compiles once.

Generated modules live in :func:`cache_dir`, named by a hash of the structure and of the
sources of flexjoint's compiled code, and numba caches their machine code beside them; an edit
of flexjoint or a new structure gives a new name, so a stale module is never loaded.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from ..fused import (
    COMPENSATOR,
    DAFC,
    FL,
    I_MODEL,
    I_N,
    I_NPARTS,
    I_PARTS,
    I_PLANT,
    PD,
    SP,
)
from ..kernels import arm_block
from . import lanes, rhs, source  # noqa: F401  (imported now: _GENERATOR describes them)

#: Controller parts with a specialised form (Taylor-mode laws stay in the general loop).
SUPPORTED_PARTS = {FL, SP, PD, COMPENSATOR, DAFC}
#: Largest arm specialised: generating the closed form costs about 1 s at 3 joints, 20 s at 4.
MAX_JOINTS = 3
#: In ``auto`` mode, runs shorter than this many RK4 steps use the general loop: a new structure
#: costs a few seconds of code generation and compilation once (then it is cached on disk).
MIN_STEPS = 20_000
_FORMAT = 5  # bump when the generated code changes in a way the hashed sources do not show
_loaded: dict = {}


def cache_dir() -> Path:
    """Where generated modules go: ``$FLEXJOINT_CACHE_DIR``, else ``$XDG_CACHE_HOME/flexjoint``,
    else ``~/.cache/flexjoint``; a ``specialised`` folder inside."""
    base = os.environ.get("FLEXJOINT_CACHE_DIR")
    if not base:
        base = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                            "flexjoint")
    return Path(base) / "specialised"


def mode() -> str:
    """``$FLEXJOINT_SPECIALISE``: ``auto`` (the default: runs of at least :data:`MIN_STEPS`
    steps), ``always`` or ``never``."""
    value = os.environ.get("FLEXJOINT_SPECIALISE", "auto").strip().lower() or "auto"
    if value not in ("auto", "always", "never"):
        from ..errors import InputError

        raise InputError("FLEXJOINT_SPECIALISE", f"must be auto, always or never, got {value!r}")
    return value


def wanted(steps: int) -> bool:
    """Whether a run of ``steps`` RK4 steps should use specialised code (see :func:`mode`)."""
    m = mode()
    return m == "always" or (m == "auto" and steps >= MIN_STEPS)


def structure(pf: np.ndarray, pi: np.ndarray) -> tuple | None:
    """The structure key of a plan (what the generated code depends on), or None if the plan
    has a piece without a specialised form: a Taylor-mode law, more than :data:`MAX_JOINTS`
    joints, or a DH twist that is not a multiple of pi/2."""
    from ..closed_form import pattern

    n = int(pi[I_N])
    codes = [int(c) for c in pi[I_PARTS:I_PARTS + pi[I_NPARTS]]]
    if n > MAX_JOINTS or not set(codes) <= SUPPORTED_PARTS:
        return None
    size = arm_block(n)
    plant = pattern(pf[pi[I_PLANT]:pi[I_PLANT] + size], n)
    model = pattern(pf[pi[I_MODEL]:pi[I_MODEL] + size], n)
    if not (_snapped(plant, n) and _snapped(model, n)):
        return None
    return (tuple(int(v) for v in pi), int(pf.size), plant, model)


def _snapped(key: tuple, n: int) -> bool:
    # every DH twist a multiple of pi/2: the closed form stays short (a general twist makes
    # sympy's expansion minutes long and the code long)
    return all(key[16 * i + 4 * r + c] is not None for i in range(n) for r in range(3) for c in range(3))


def _generator_hash() -> str:
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for path in [here.parent / "closed_form.py", *sorted(here.glob("*.py"))]:
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


#: The generator's own sources as this process imported them (read once, at import).
_GENERATOR = _generator_hash()


def _stamp() -> str:
    """The sources generated code depends on: the generator and the compiled flexjoint code
    it calls (:func:`flexjoint._numba_cache.source_stamp`, once per process)."""
    from .._numba_cache import PACKAGE_DIR, _process_stamp

    return hashlib.sha256((_process_stamp(PACKAGE_DIR) + _GENERATOR).encode()).hexdigest()


def module_for(pf: np.ndarray, pi: np.ndarray):
    """The compiled specialised module of this plan's structure (generated, written and
    imported on first use), or None if the structure has none or the cache cannot be written."""
    key = structure(pf, pi)
    if key is None:
        return None
    if key in _loaded:
        return _loaded[key]
    name = "flexjoint_specialised_" + hashlib.sha256(repr((_FORMAT, _stamp(), key)).encode()).hexdigest()[:20]
    path = cache_dir() / f"{name}.py"
    try:
        if not path.exists():
            from ..io import write_text_atomic

            path.parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(path, source.source(key, _stamp()))
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except OSError as exc:
        warnings.warn(f"flexjoint: cannot write specialised code to {path.parent} ({exc}); set "
                      "FLEXJOINT_CACHE_DIR to a writable folder. The general compiled loop runs instead.",
                      RuntimeWarning, stacklevel=2)
        module = None
    _loaded[key] = module
    return module
