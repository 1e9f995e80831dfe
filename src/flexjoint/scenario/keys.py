"""The reference of every scenario key, written from the schema itself (so it cannot drift): the
pydantic models of :mod:`flexjoint.scenario.schema` and each controller part's ``Params``.

``python -m flexjoint.scenario.keys`` prints it as markdown; the documentation site builds its
"Scenario keys" page from :func:`markdown`.
"""

from __future__ import annotations

import typing

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

#: Sections in the order a scenario file usually has them, with what each is for.
SECTIONS = {
    "arm": "The rigid arm: a preset, a DH table (`links`) or a robot file (`urdf`, `base`, `tip`).",
    "drive": "The geared motors and elastic joints, eq. (4)-(5); a scalar for every joint or one value per joint. "
             "With R, L, kb and km the drive is electric and takes the motor voltage.",
    "initial": "The initial state.",
    "reference": "The desired trajectory q_ref(t): `cubic` (eq. (63)), `quintic`, `septic` (rest to rest), `sine`, "
                 "`fourier` (a finite series, for identification).",
    "controller": "The control law: `kind` names its parts joined by `+`; each part takes its own keys (below).",
    "simulation": "The integrator and its outputs.",
    "model_error": "Scale factors of the controller's model against the true plant (the plant keeps its values).",
    "payload": "A payload fixed to the end effector (plant only).",
    "disturbance": "An external link-side torque phi, eq. (39).",
    "noise": "Gaussian measurement noise, seeded.",
    "actuator": "Input limits.",
}


def _type(annotation) -> str:
    """A type in words: ``number > 0, or one per joint``, ``one of 'rk4', 'RK45'``, ..."""
    import annotated_types

    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is type(None):
        return "none"
    if origin is typing.Annotated:
        base, bounds = _type(args[0]), []
        for meta in getattr(args[1], "metadata", ()) if len(args) > 1 else ():
            for attr, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
                if isinstance(meta, getattr(annotated_types, attr.capitalize())):
                    bounds.append(f"{sign} {getattr(meta, attr):g}")
        return " ".join([base, *bounds])
    if origin is typing.Literal:
        return "one of " + ", ".join(f"`{a!r}`" for a in args)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        kept = [a for a in args if a is not type(None)]
        if len(kept) == 2 and typing.get_origin(kept[0]) is not list and typing.get_origin(kept[1]) is list \
                and typing.get_args(kept[1])[0] == kept[0]:
            return f"{_type(kept[0])}, or a list (one per joint)"
        return ", or ".join(_type(a) for a in kept)
    if origin is list:
        return f"list of {_type(args[0])}" if args else "list"
    if origin is dict or annotation is dict:
        return "table"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "table"
    return {float: "number", int: "integer", str: "text", bool: "true or false"}.get(annotation, str(annotation))


def _default(info) -> str:
    if info.default is PydanticUndefined and info.default_factory is None:
        return "required"
    value = info.default_factory() if info.default_factory is not None else info.default
    if isinstance(value, BaseModel):
        return "below"
    return "—" if value is None else f"`{value!r}`"


def _rows(model: type[BaseModel], prefix: str) -> list[str]:
    out = []
    for name, info in model.model_fields.items():
        annotation = info.annotation
        out.append(f"| `{prefix}{name}` | {_type(annotation)} | {_default(info)} | {(info.description or '').strip()} |")
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):  # a table of its own keys
            out += _rows(annotation, f"{prefix}{name}.")
    return out


def markdown() -> str:
    """The reference of every key, section by section, as markdown."""
    from ..control.registry import builtin
    from .schema import _SECTIONS, REFERENCE_PARAMS, Scenario

    lines = ["# Scenario keys", "",
             "Every key a scenario file (TOML) or an override (`--set key=value`, `overrides={...}`) takes, written "
             "from flexjoint's schema when these pages are built. Unknown keys are errors, and so are keys the run "
             "would not use. Units are SI, angles in rad.", "",
             "## Top level", "", "| key | type | default | meaning |", "|---|---|---|---|"]
    for name in ("name", "description", "provenance", "compare"):
        info = Scenario.model_fields[name]
        lines.append(f"| `{name}` | {_type(info.annotation)} | {_default(info)} | {(info.description or '').strip()} |")
    for section, text in SECTIONS.items():
        lines += ["", f"## `[{section}]`", "", text, ""]
        if section == "controller":
            lines += ["| part | kind | what it is |", "|---|---|---|"]
            parts = builtin()
            for kind, cls in parts.items():
                first = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
                lines.append(f"| `{kind}` | {'a complete law' if cls.complete else 'an add-on (sum it with a law)'}"
                             f"{', an output stage' if cls.wraps else ''} | {first} |")
            for kind, cls in parts.items():
                rows = _rows(cls.Params, "controller.")
                if rows:
                    lines += ["", f"### `{kind}`", "", "| key | type | default | meaning |", "|---|---|---|---|",
                              *rows]
            continue
        model = _SECTIONS[section]
        lines += ["| key | type | default | meaning |", "|---|---|---|---|", *_rows(model, f"{section}.")]
        if section == "reference":
            lines += ["", "Each kind takes these keys (defaults):", "", "| kind | keys |", "|---|---|"]
            lines += [f"| `{kind}` | " + ", ".join(f"`{k}`" + ("" if v is None else f" = {v!r}") for k, v in keys.items())
                      + " |" for kind, keys in REFERENCE_PARAMS.items()]
        if section == "arm":
            from .schema import LinkSpec

            lines += ["", "Each entry of `arm.links` (`arm.links.2.mass` addresses link 2):", "",
                      "| key | type | default | meaning |", "|---|---|---|---|", *_rows(LinkSpec, "arm.links.N.")]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(markdown())
