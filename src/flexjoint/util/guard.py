"""Guards of the long commands (sweep, tune): one process per output folder, and Ctrl-C as a
request to stop at the next safe point."""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError


@contextmanager
def only_one(out: Path, lock_name: str, what: str):
    """Hold ``out/<lock_name>`` (an exclusive ``flock``) for the body: a second process doing
    ``what`` into the same folder is refused (exit 2, naming the process that holds it) instead of
    writing over the first one's results. The lock ends with the process, however it ends."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): unguarded
        yield
        return
    lock = open(Path(out) / lock_name, "a+")
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.seek(0)
            holder = lock.read().strip() or "another process"
            raise InputError("--out", f"another {what} ({holder}) is writing into {out}; wait for it to end, "
                                      "or choose another --out") from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"pid {os.getpid()}")
        lock.flush()
        yield
    finally:
        lock.close()


@contextmanager
def stop_on_sigint(raise_now: bool):
    """Ctrl-C sets the yielded event; with ``raise_now`` (a body that waits in Python, e.g. on a
    Dask cluster) it also raises KeyboardInterrupt, and a second Ctrl-C always does."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set() or raise_now:
            stop.set()
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)
