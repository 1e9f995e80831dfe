"""The study's storage: Optuna's journal file (append-only, one JSON line per event) in the
output folder, opened so that no crash leaves it unreadable.

A process killed while appending can leave a last line without its newline, or one that is not
JSON; Optuna would refuse the file once anything is appended after it. Only this process writes
the journal (the folder is locked for the study), so before opening it a torn last line is cut
off, and a lock file left by a killed process is removed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ...util.errors import InputError

FILE = "study.journal"
STUDY = "flexjoint"


def optuna():
    """The optuna module, or the one-line error naming the extra that installs it."""
    try:
        import optuna as module
    except ImportError:
        raise InputError("flexjoint tune", "needs Optuna, which is not installed; install the tune extra: "
                                           "pip install 'flexjoint[tune]'") from None
    module.logging.set_verbosity(module.logging.WARNING)
    return module


def repair(path: Path) -> int:
    """Cut a torn last line off the journal at ``path``; the number of bytes cut."""
    if not path.is_file():
        return 0
    data = path.read_bytes()
    keep = len(data)
    if data and not data.endswith(b"\n"):
        keep = data.rfind(b"\n") + 1
    else:
        last = data[:-1].rfind(b"\n") + 1 if data else 0
        try:
            if data:
                json.loads(data[last:])
        except ValueError:
            keep = last
    if keep < len(data):
        with open(path, "r+b") as fh:
            fh.truncate(keep)
            fh.flush()
            os.fsync(fh.fileno())
    return len(data) - keep


def storage(out: Path):
    """Optuna's journal storage in ``out`` (repaired first; see the module docstring)."""
    module = optuna()
    from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock, JournalStorage

    path = Path(out) / FILE
    repair(path)
    lock = Path(str(path) + ".lock")
    if lock.exists():  # left by a killed process: this one holds the folder
        lock.unlink()
    backend = JournalFileBackend(str(path), lock_obj=JournalFileOpenLock(str(path)))
    del module
    return JournalStorage(backend)
