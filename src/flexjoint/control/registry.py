"""Which class a ``controller.kind`` part names, and the parameter model of a kind.

A part is a built-in name (every :class:`~flexjoint.control.law.Law` subclass with a ``kind``
defined in a module of this package, found by walking the package: adding a controller is adding
its module), a user's ``"file.py:Class"`` (relative to the scenario file, else the working
folder), a module path ``"package.module:Class"``, or an entry point of the group
``flexjoint.controllers``. A kind joins parts with ``+``; its parameter model merges theirs.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import pkgutil
import sys
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, create_model

from ..util.errors import InputError
from .law import USER_MODULE_PREFIX, Law

GROUP = "flexjoint.controllers"


@lru_cache(maxsize=1)
def builtin() -> dict[str, type]:
    """Built-in parts by kind, in the order of their modules."""
    package = __name__.rpartition(".")[0]
    found: dict[str, type] = {}
    for info in sorted(pkgutil.iter_modules([str(Path(__file__).parent)]), key=lambda i: i.name):
        module = importlib.import_module(f"{package}.{info.name}")
        for obj in vars(module).values():
            if isinstance(obj, type) and issubclass(obj, Law) and obj.__module__ == module.__name__ and obj.kind:
                found.setdefault(obj.kind, obj)
    return found


def _from_file(path: Path, name: str, spec_text: str) -> type:
    if not path.is_file():
        raise InputError("controller.kind", f"{spec_text!r}: file {str(path)!r} not found")
    # stable across processes (``hash()`` of a str is salted per process): the compiled module
    # of a structure is named from its laws' identities, which name this module
    where = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
    module_name = f"{USER_MODULE_PREFIX}{where}_{path.stem}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        sys.modules.pop(module_name, None)
        raise InputError("controller.kind", f"{spec_text!r}: importing {path} failed: {type(exc).__name__}: "
                                            f"{exc}") from None
    return _attribute(module, name, spec_text)


def _attribute(module, name: str, spec_text: str) -> type:
    cls = getattr(module, name, None)
    if not (isinstance(cls, type) and issubclass(cls, Law)):
        raise InputError("controller.kind", f"{spec_text!r}: {name!r} is not a flexjoint.control.Law subclass in "
                                            f"{getattr(module, '__file__', module.__name__)}")
    return cls


def _entry_point(name: str):
    from importlib.metadata import entry_points

    for ep in entry_points(group=GROUP):
        if ep.name == name:
            return ep
    return None


def resolve(part: str, base: Path | None = None) -> type:
    """The class of one part of ``controller.kind``."""
    table = builtin()
    if part in table:
        return table[part]
    if ":" in part:
        where, _, name = part.rpartition(":")
        if where.endswith(".py"):
            path = Path(where)
            if not path.is_absolute():
                path = (base or Path.cwd()) / path
            return _from_file(path, name, part)
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise InputError("controller.kind", f"{part!r}: cannot import {where!r} ({exc})") from None
        return _attribute(module, name, part)
    ep = _entry_point(part)
    if ep is not None:
        cls = ep.load()
        if not (isinstance(cls, type) and issubclass(cls, Law)):
            raise InputError("controller.kind", f"entry point {part!r} of {GROUP} is not a Law subclass")
        return cls
    raise InputError("controller.kind", f"{part!r} is not valid; join distinct parts from {', '.join(table)} "
                                        "with '+', e.g. \"fl+compensator\", or name your own law as "
                                        "\"file.py:Class\" (docs/custom-controllers.md)")


def parts(kind: str, base: Path | None = None) -> list[type]:
    """The classes of ``kind``'s parts; refuses repeated parts and two complete laws."""
    if not isinstance(kind, str) or not kind.strip():
        raise InputError("controller.kind", "is required: one control law, optionally + compensator, e.g. \"fl\"")
    names = [p.strip() for p in kind.split("+")]
    if len(set(names)) != len(names):
        raise InputError("controller.kind", f"{kind!r} is not valid; join distinct parts with '+'")
    classes = [resolve(name, base) for name in names]
    whole = [name for name, cls in zip(names, classes) if cls.complete]
    if len(whole) > 1:
        raise InputError("controller.kind", f"{kind!r} combines {' and '.join(whole)}, each a complete control law; "
                                            "use one of them, optionally + compensator")
    return classes


class ControllerParams(BaseModel):
    """Base of every kind's merged parameter model (``kind`` plus each part's keys)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
    kind: str

    def __reduce__(self):  # the model class is made at run time: pickle by kind and values
        return _rebuild, (self.kind, self.model_dump())


def _rebuild(kind: str, data: dict) -> ControllerParams:
    return params_model(kind, parts(kind)).model_validate(data)


def params_model(kind: str, classes: list[type]) -> type[ControllerParams]:
    """The parameter model of ``kind``: its parts' fields merged (a key two parts share, such as
    ``k1`` of dafc and compensator, is one value for both)."""
    return _merged(kind, tuple(classes))


@lru_cache(maxsize=256)
def _merged(kind: str, classes: tuple) -> type[ControllerParams]:
    fields: dict = {}
    for cls in classes:
        for name, info in cls.Params.model_fields.items():
            if name in fields and repr(fields[name][1]) != repr(info):
                raise InputError("controller.kind", f"{kind!r}: parts disagree on key {name!r}")
            fields.setdefault(name, (info.annotation, info))
    return create_model(f"Controller[{kind}]", __base__=ControllerParams, kind=(Literal[kind], ...), **fields)


def users_of(key: str) -> list[str]:
    """The built-in parts that take ``key``."""
    return [kind for kind, cls in builtin().items() if key in cls.Params.model_fields]
