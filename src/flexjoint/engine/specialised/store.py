"""The on-disk cache of generated code: where it lives, and one writer per entry.

Every entry is named by a hash of what it is made from (a closed form by its arm pattern and
generator, a compiled library by the text of its source and the compiler), so an entry never
goes stale: other inputs give another name. Two processes that need the same missing entry at
once must not both build it: :func:`building` holds an exclusive lock on the entry's lock file
while one of them builds, and the other, once it gets the lock, finds the entry there.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path


def cache_dir() -> Path:
    """Where generated code goes: ``$FLEXJOINT_CACHE_DIR``, else ``$XDG_CACHE_HOME/flexjoint``,
    else ``~/.cache/flexjoint``; a ``specialised`` folder inside."""
    base = os.environ.get("FLEXJOINT_CACHE_DIR")
    if not base:
        base = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
                            "flexjoint")
    return Path(base) / "specialised"


def digest(*parts: str | bytes) -> str:
    """sha256 (hex) of ``parts``, each length-prefixed (no two sequences hash alike)."""
    h = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        h.update(b"%d:" % len(data))
        h.update(data)
    return h.hexdigest()


@contextlib.contextmanager
def building(path: Path) -> Iterator[bool]:
    """Hold the build lock of entry ``path`` (a file ``<path>.lock`` beside it); yields whether
    the entry is still missing, i.e. whether the caller must build it now.

    The lock is ``flock`` (POSIX) or ``msvcrt.locking`` (Windows), released when the process
    dies; a folder without file locks builds unlocked (the entry is still written atomically).
    """
    from ...util.numba_cache import _lock_fd, _unlock_fd

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = path.with_name(path.name + ".lock")
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError:
        yield not path.exists()
        return
    try:
        try:
            _lock_fd(fd)
            locked = True
        except OSError:
            locked = False
        try:
            yield not path.exists()
        finally:
            if locked:
                with contextlib.suppress(OSError):
                    _unlock_fd(fd)
    finally:
        os.close(fd)


_noticed: set = set()


def notice(text: str) -> None:
    """One line on stderr before a compilation a user waits for (once per process and text)."""
    if text not in _noticed:
        _noticed.add(text)
        print(f"flexjoint: {text}", file=sys.stderr, flush=True)
