"""What an export writes and where: the result record, the C name, the output folder."""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..util.errors import InputError


@dataclass
class Export:
    """What an export wrote: ``files`` (paths), the C ``name``, and the ``lowered`` form."""

    name: str
    out: Path
    files: list[Path] = field(default_factory=list)
    compiled: bool = False
    lowered: object = None


def c_name(text: str, notice: bool = True) -> str:
    """``text`` as a C identifier (every other character becomes ``_``; a leading digit gets a
    ``_`` before it), with a notice on stderr when it changed."""
    name = re.sub(r"\W", "_", text, flags=re.ASCII)
    if not name or name[0].isdigit():
        name = "_" + name
    if name != text and notice:
        print(f"flexjoint: notice: {text!r} is not a C identifier; the exported names use {name!r}",
              file=sys.stderr, flush=True)
    return name


def prepare_out(out: Path, force: bool) -> Path:
    """``out``, created; an existing non-empty folder needs ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError("--out", f"{out} is a file; give a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise InputError("--out", f"{out} exists and is not empty; pass --force to write into it, or choose "
                                  "another folder")
    out.mkdir(parents=True, exist_ok=True)
    return out
