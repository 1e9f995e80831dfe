"""The system C compiler: finding it, and building objects, shared libraries and programs.

``$CC`` if set (a command, possibly with flags), else the first of ``cc``, ``gcc``, ``clang`` on
the PATH. The exported code is C99 with warnings as errors (:data:`STRICT`).
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
from pathlib import Path

from .errors import InputError

#: The flags the exported code is held to.
STRICT = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror")


def find() -> list[str] | None:
    """The compiler command, or None if there is none."""
    given = os.environ.get("CC", "").strip()
    if given:
        cmd = shlex.split(given)
        return cmd if shutil.which(cmd[0]) else None
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def require(what: str) -> list[str]:
    """The compiler, or an :class:`InputError` saying there is none (exit 2)."""
    cmd = find()
    if cmd is None:
        given = os.environ.get("CC", "").strip()
        found = f"CC={given!r} is not a command" if given else "no C compiler (cc, gcc or clang) on the PATH"
        raise InputError("C compiler", f"{found}: {what} needs one; install gcc (apt-get install gcc) or set CC, "
                                       "or pass --sources-only to write the sources without compiling")
    return cmd


def run(cmd: list[str], cwd: Path | None = None) -> None:
    """Run a compiler command; a failure is an error quoting the compiler's first lines."""
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        detail = " | ".join(lines[:6])
        raise RuntimeError(f"the C compiler failed ({shlex.join(cmd)}): {detail}")


def check(sources: list[Path], include: list[Path] = ()) -> None:
    """Compile ``sources`` with :data:`STRICT` flags into objects that are thrown away."""
    import tempfile

    cc = require("checking the exported C")
    with tempfile.TemporaryDirectory() as tmp:
        for src in sources:
            run([*cc, *STRICT, *[f"-I{d}" for d in include], "-c", str(src), "-o", str(Path(tmp) / (src.stem + ".o"))])


def shared_library(sources: list[Path], out: Path, include: list[Path] = (), flags: tuple = STRICT) -> Path:
    """Build a shared library of ``sources`` at ``out`` (``-shared -fPIC``, linked with -lm)."""
    cc = require("building a shared library")
    run([*cc, *flags, "-fPIC", "-shared", *[f"-I{d}" for d in include], *map(str, sources), "-o", str(out), "-lm"])
    return out
