"""The named controllers and conditions of ``flexjoint compare`` (``matrix/*.toml``)."""

from __future__ import annotations

import tomllib
from importlib import resources


def _table(name: str) -> dict[str, dict]:
    return tomllib.loads((resources.files("flexjoint.scenario") / "matrix" / f"{name}.toml").read_text())


def controllers() -> dict[str, dict]:
    """Named controllers: ``{name: {"description": ..., "kind": ..., gains...}}``."""
    return _table("controllers")


def search_spaces() -> dict[str, dict[str, str]]:
    """The search space of each named controller for ``flexjoint tune-compare``:
    ``{name: {controller key: DIST}}`` (``matrix/search.toml``)."""
    return _table("search")


def conditions() -> dict[str, dict]:
    """Named conditions: ``{name: {"description": ..., "set": {dotted key: value}}}``."""
    return _table("conditions")


def fits(entry: dict, electric: bool) -> bool:
    """Whether a named controller or condition runs on a drive of this kind (its ``drive`` key:
    ``"electric"``, ``"torque"`` or none)."""
    return entry.get("drive") in (None, "electric" if electric else "torque")


def condition_overrides(scenario, name: str) -> dict:
    """The overrides of the named condition ``name`` on ``scenario`` (a validated Scenario): its
    ``set``, then its ``scale`` factors of the scenario's own resolved values."""
    entry = conditions()[name]
    return {**entry.get("set", {}), **scaled(scenario, entry.get("scale", {}))}


def scaled(scenario, factors: dict) -> dict:
    """Overrides that multiply the scenario's resolved values (a condition's ``scale`` table)."""
    import numpy as np

    from ..util.errors import InputError

    data = scenario.model_dump()
    out = {}
    for key, factor in factors.items():
        node = data
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is None:
            raise InputError(key, f"a condition scales it, but {scenario.name} does not set it")
        out[key] = (np.asarray(node, dtype=float) * float(factor)).tolist()
    return out


def controller_table(scenario, name: str) -> dict:
    """The ``[controller]`` table of the named controller ``name`` for ``scenario``: the table's
    entry, with the scenario's own ``[compare.<name>]`` gains, and on an electric drive a torque
    law under the current loop (:func:`on_electric_drive`)."""
    table = {k: v for k, v in controllers()[name].items() if k not in ("description", "drive")}
    table.update(scenario.compare.get(name, {}))
    if scenario.drive.R is not None:
        table["kind"] = on_electric_drive(table["kind"])
    return table


def on_electric_drive(kind: str) -> str:
    """The kind that runs a named controller on an electric drive: a torque law under the PI
    current loop (``+current``), a voltage law as it is."""
    from ..control.registry import parts

    classes = parts(kind)
    if any(getattr(c, "output", "torque") == "voltage" for c in classes):
        return kind
    return f"{kind}+current"
