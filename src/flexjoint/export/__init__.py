"""Carrying a scenario out of Python: its traced laws as C, and its arm as an FMU.

The compiled loop traces every law (built-in or a user's) into straight-line statements
(:mod:`flexjoint.engine.specialised`); numba executes them. This package prints the same statements as
C99 (:mod:`.cprint`), so a law is still defined once:

- :func:`c`: ``flexjoint_<name>.h/.c``, the controller with its reference, and
  ``flexjoint_<name>_plant.h/.c``, the plant, for a real-time loop (docs/export.md);
- :func:`fmu`: an FMI 2.0 co-simulation FMU of the closed loop or of the plant alone
  (:mod:`.fmu_writer`).

Modules: :mod:`.cprint` (the C printer), :mod:`.newton_euler` (the Newton-Euler kernel traced
into a C function), :mod:`.lower` (a scenario's statements cut into the C files' units),
:mod:`.source` (the controller and plant files), :mod:`.fmu_writer` (the FMU), :mod:`.output` (the result and
the output folder), :mod:`.compiler` (the
system C compiler).
"""

from __future__ import annotations

import re
from pathlib import Path

from ..util.errors import InputError
from .output import Export, c_name, prepare_out

__all__ = ["Export", "c", "fmu", "c_name", "FORMATS"]

FORMATS = ("c", "fmu")


def _scenario(scenario, overrides):
    from ..scenario.schema import Scenario, load_scenario

    if isinstance(scenario, Scenario) and not overrides:
        return scenario
    return load_scenario(scenario, overrides or {})


def lowered(scenario, overrides: dict | None = None, name: str | None = None):
    """The scenario traced for printing (:func:`.lower.lower`) under C name ``name`` (default:
    the scenario's name, sanitised)."""
    from .lower import lower

    sc = _scenario(scenario, overrides)
    base = re.sub(r" \(.*\)$", "", sc.name) if overrides else sc.name  # without the overrides load_scenario adds
    return lower(sc, c_name(name or base))


def c(scenario, out: str | Path, overrides: dict | None = None, name: str | None = None, force: bool = False,
      sources_only: bool = False) -> Export:
    """Write the C99 controller and plant of ``scenario`` (a name, a path or a
    :class:`~flexjoint.scenario.schema.Scenario`) into folder ``out``.

    Parameters
    ----------
    overrides : dict, optional
        ``{"key.path": value}``, as ``--set`` gives them.
    name : str, optional
        The C name (default the scenario's name; sanitised to an identifier with a notice).
    force : bool
        Write into an existing non-empty folder.
    sources_only : bool
        Do not compile the files as a check (with ``-std=c99 -O2 -Wall -Wextra -Werror``).

    Returns
    -------
    Export
        ``files``: ``flexjoint_<name>.h/.c`` (controller, reference) and
        ``flexjoint_<name>_plant.h/.c`` (plant).
    """
    from ..util.atomic import write_text_atomic
    from .source import controller_files, plant_files

    if not sources_only:
        from ..util.compiler import require

        require("exporting C (it compiles the files as a check)")
    low = lowered(scenario, overrides, name)
    out = prepare_out(out, force)
    result = Export(low.name, out, lowered=low)
    for fname, text in {**controller_files(low), **plant_files(low)}.items():
        write_text_atomic(out / fname, text)
        result.files.append(out / fname)
    if not sources_only:
        from ..util.compiler import check

        check([f for f in result.files if f.suffix == ".c"], [out])
        result.compiled = True
    return result


def fmu(scenario, out: str | Path, kind: str = "closed-loop", overrides: dict | None = None, name: str | None = None,
        force: bool = False, sources_only: bool = False) -> Export:
    """Write an FMI 2.0 co-simulation FMU of ``scenario`` as ``out/<name>.fmu``: ``kind``
    ``"closed-loop"`` (controller and plant; inputs: a link-side disturbance) or ``"plant"``
    (inputs: the motor torques, or voltages on an electric drive). See :mod:`.fmu_writer`."""
    from .fmu_writer import write_fmu

    if kind not in ("closed-loop", "plant"):
        raise InputError("--fmu-kind", f"must be closed-loop or plant, got {kind!r}")
    if not sources_only:
        from ..util.compiler import require

        require("building an FMU's binary")
    low = lowered(scenario, overrides, name)
    out = prepare_out(out, force)
    return write_fmu(low, out, kind, sources_only)
