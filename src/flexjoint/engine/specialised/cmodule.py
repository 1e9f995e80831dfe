"""A structure's C units compiled by the system C compiler and called through ctypes.

:class:`CModule` has the interface the engine uses of a generated numba module
(``extend``, ``_loop``, ``_batch_lanes``, ``CODE``), so the engine does not care which ran.
Each unit (single runs, batches) is compiled when first called, into a shared library in the
cache folder named by a hash of its C text, the compiler's identity and flags, and the CPU
(``-march=native``): nothing else can make a library stale, so a library is never rebuilt for
an edit that leaves the text alone, and is rebuilt for every edit that does not. Two processes
that need the same library at once compile it once (:func:`.store.building`).

Threads: a batch splits its groups of LANES runs over ``numba.get_num_threads()`` threads
(ctypes releases the GIL during each call), as the numba form's ``prange`` does.
"""

from __future__ import annotations

import ctypes
import functools
import os
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from .lanes import LANES

#: Flags of the generated code: C99 as the export's, no contraction into FMAs (the numba form
#: rounds every operation on its own), errno-free sqrt, vector units of this CPU, and the
#: ``omp simd`` loops of the lanes. ``-fno-trapping-math`` lets gcc evaluate both arms of a
#: select, which the lanes' loops need to vectorise; it changes no value (no option that
#: reassociates, drops signed zeros or assumes finite numbers is on), and it is what LLVM, and so
#: numba, assumes by default.
FLAGS = ("-std=c99", "-O2", "-march=native", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math",
         "-fopenmp-simd", "-fPIC", "-shared")
#: GCC's passes that find nothing to do in the generated code and cost a third of its compile
#: time: the tracer computes every common subexpression once already (global CSE and partial
#: redundancy elimination), and the post-allocation scheduler gains nothing on out-of-order CPUs
#: (measured: the same rates per step and per batch, 1.85 s against 2.76 s for a 7,600-line unit).
#: Neither changes a value. Other compilers (clang) get FLAGS alone.
GCC_FLAGS = ("-fno-gcse", "-fno-tree-pre", "-fno-schedule-insns2")
_P = ctypes.c_void_p
_I = ctypes.c_int64
_D = ctypes.c_double
_SIGNATURES = {
    "fj_extend": (None, [_I, _P]),
    "fj_loop_scratch": (_I, []),
    "fj_loop": (None, [_P, _D, _I, _I, _I, _D, _P, _I, _P, _I, _P, _P, _P, _P, _P, _P, _P, _P]),
    "fj_rhs_call": (None, [_D, _P, _P, _I, _P, _I, _P, _P, _P, _P]),
    "fj_lanes_scratch": (_I, []),
    "fj_batch_lanes": (None, [_I, _I, _I, _P, _D, _I, _I, _I, _D, _P, _P, _P, _P]),
    "fj_playback_scratch": (_I, []),
    "fj_playback": (None, [_I, _I, _P, _P, _D, _I, _I, _P, _I, _D, _P, _P, _I, _P, _P, _P]),
}
#: Seconds per thousand lines of C, for the compile notice until this machine has measured its own.
_RATE = 0.6
_lock = threading.Lock()


class CompileError(RuntimeError):
    """The C compiler failed on generated code (the message quotes it)."""


@functools.lru_cache(maxsize=None)
def compiler() -> tuple[str, ...] | None:
    """The compiler command (:func:`flexjoint.util.compiler.find`), or None."""
    from ...util.compiler import find

    cmd = find()
    return tuple(cmd) if cmd else None


@functools.lru_cache(maxsize=None)
def _version(cmd: tuple) -> str:
    try:
        return subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "?"


def flags(cmd: tuple) -> tuple[str, ...]:
    """The flags ``cmd`` compiles with: :data:`FLAGS`, and :data:`GCC_FLAGS` if it is GCC."""
    version = _version(cmd).lower()
    gcc = "free software foundation" in version and "clang" not in version
    return FLAGS + (GCC_FLAGS if gcc else ())


@functools.lru_cache(maxsize=None)
def _identity(cmd: tuple) -> str:
    """What a library depends on besides its text: the compiler's version, flags and the CPU."""
    version = _version(cmd)
    try:
        import llvmlite.binding as llvm

        cpu = llvm.get_host_cpu_name() + llvm.get_host_cpu_features().flatten()
    except Exception:  # pragma: no cover - numba's llvmlite is always there
        import platform

        cpu = platform.processor() or platform.machine()
    return "\0".join([shlex.join(cmd), version.splitlines()[0] if version else "?", " ".join(flags(cmd)), cpu])


def _rate_file() -> Path:
    from .store import cache_dir

    return cache_dir() / "c-compile-rate.txt"


def estimate(lines: int) -> float:
    """Seconds a unit of ``lines`` lines should take to compile here (the last measured rate)."""
    try:
        rate = float(_rate_file().read_text().split()[0])
    except (OSError, ValueError, IndexError):
        rate = _RATE
    return max(0.2, rate * lines / 1000.0)


def _seconds(seconds: float) -> str:
    """A compile time as the notice says it."""
    return "under a second" if seconds < 1.0 else f"about {seconds:.0f} s"


def _remember_rate(lines: int, seconds: float) -> None:
    from ...util.atomic import write_text_atomic

    try:
        write_text_atomic(_rate_file(), f"{seconds / max(lines, 1) * 1000.0:.4f}\n")
    except OSError:
        pass


def build(source: str, what: str) -> Path:
    """The shared library of C ``source`` (compiled now, announced as ``what``, unless cached)."""
    from .store import building, cache_dir, digest, notice

    cmd = compiler()
    if cmd is None:
        raise CompileError("no C compiler")
    name = "c-" + digest(_identity(cmd), source)[:24]
    lib = cache_dir() / f"{name}.so"
    if lib.exists():
        return lib
    with building(lib) as missing:
        if missing:
            lines = source.count("\n")
            notice(f"compiling {what} (C, {lines} lines, {_seconds(estimate(lines))}; first run only)")
            c_file = lib.with_suffix(".c")
            c_file.write_text(source)
            tmp = lib.with_name(f".{lib.name}.{os.getpid()}.tmp")
            start = time.perf_counter()
            proc = subprocess.run([*cmd, *flags(cmd), str(c_file), "-o", str(tmp), "-lm"], capture_output=True,
                                  text=True)
            if proc.returncode != 0:
                tmp.unlink(missing_ok=True)
                detail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[:6])
                raise CompileError(f"the C compiler failed on {c_file} ({shlex.join(cmd)}): {detail}")
            os.replace(tmp, lib)
            _remember_rate(lines, time.perf_counter() - start)
    return lib


def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    for fn, (res, args) in _SIGNATURES.items():
        f = getattr(lib, fn, None)
        if f is not None:
            f.restype, f.argtypes = res, args
    return lib


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


class CModule:
    """The compiled code of one structure, in C (see the module docstring)."""

    def __init__(self, name: str, code: str, sizes: dict, units: dict, description: str):
        self.__name__ = name
        self.CODE = code
        self.N, self.EXTENDED, self.SIZE, self.WSIZE = sizes["n"], sizes["extended"], sizes["size"], sizes["wsize"]
        self._units = units  # "_loop" / "_batch_lanes" -> C source
        self._libs: dict[str, ctypes.CDLL] = {}
        self._description = description

    def ready(self, unit: str) -> bool:
        return unit in self._libs

    def _lib(self, unit: str) -> ctypes.CDLL:
        lib = self._libs.get(unit)
        if lib is None:
            with _lock:
                if unit not in self._libs:
                    what = "the closed loop" if unit == "_loop" else "the batch in SIMD lanes"
                    self._libs[unit] = _load(build(self._units[unit], f"{what} of {self._description}"))
                lib = self._libs[unit]
        return lib

    def _any(self) -> ctypes.CDLL:
        return next(iter(self._libs.values())) if self._libs else self._lib("_loop")

    def extend(self, pfs) -> np.ndarray:
        """Parameter sets (..., SIZE) with their hoisted values appended: (..., EXTENDED)."""
        pfs = np.asarray(pfs, dtype=float)
        out = np.zeros(pfs.shape[:-1] + (self.EXTENDED,))
        out[..., :self.SIZE] = pfs
        self._any().fj_extend(int(np.prod(out.shape[:-1], dtype=np.int64)), _ptr(out))
        return out

    def _rhs(self, t, s, u_given, use_given, noise, row, pf, w, u_out, ds):
        """The right-hand side (:func:`flexjoint.engine.fused._rhs`) at one state, for inspection and tests:
        ds and u_out are written; every array C-contiguous float64, pf extended."""
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (s, u_given, noise, pf)]
        for a in (w, u_out, ds):
            if not (a.flags.c_contiguous and a.dtype == np.float64):
                raise ValueError("the right-hand side writes C-contiguous float arrays")
        self._lib("_loop").fj_rhs_call(float(t), _ptr(arrays[0]), _ptr(arrays[1]), int(bool(use_given)),
                                       _ptr(arrays[2]), int(row), _ptr(arrays[3]), _ptr(w), _ptr(u_out), _ptr(ds))
        return 0

    def _loop(self, s0, dt, steps, every, hold, max_state, noise, pf, keep, ts, ss, us, qr, dqr, acc):
        """:func:`flexjoint.engine.fused._loop` in C: (samples written, last step, status code, peak)."""
        lib = self._lib("_loop")
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (s0, noise, pf)]
        outs = (ts, ss, us, qr, dqr, acc)
        for a in outs:
            if not (a.flags.c_contiguous and a.dtype == np.float64):
                raise ValueError("the compiled loop needs C-contiguous float arrays")
        scratch = np.empty(lib.fj_loop_scratch())
        result = np.zeros(4)
        lib.fj_loop(_ptr(arrays[0]), float(dt), int(steps), int(every), int(hold), float(max_state), _ptr(arrays[1]),
                    int(arrays[1].shape[0]), _ptr(arrays[2]), int(bool(keep)), *map(_ptr, outs), _ptr(scratch),
                    _ptr(result))
        return int(result[0]), int(result[1]), int(result[2]), float(result[3])

    def _playback(self, s0s, starts, dt, sub, samples, u_table, linear, max_state, pfs, cols, out, ends):
        """:func:`flexjoint.engine.fused._playback` in C: the rows cut into one range per thread."""
        import numba

        lib = self._lib("_loop")
        s0s, pfs, u_table = (np.ascontiguousarray(a, dtype=float) for a in (s0s, pfs, u_table))
        starts, cols = (np.ascontiguousarray(a, dtype=np.int64) for a in (starts, cols))
        if not (out.flags.c_contiguous and out.dtype == np.float64 and ends.flags.c_contiguous
                and ends.dtype == np.int64):
            raise ValueError("the playback writes C-contiguous float64 states and int64 ends")
        count = s0s.shape[0]
        threads = max(1, min(numba.get_num_threads(), count))
        size = lib.fj_playback_scratch()
        args = (_ptr(s0s), _ptr(starts), float(dt), int(sub), int(samples), _ptr(u_table), int(bool(linear)),
                float(max_state), _ptr(pfs), _ptr(cols), int(cols.size), _ptr(out), _ptr(ends))
        bounds = np.linspace(0, count, threads + 1).astype(np.int64)

        def work(k: int) -> None:
            scratch = np.empty(size)
            lib.fj_playback(int(bounds[k]), int(bounds[k + 1]), *args, _ptr(scratch))

        if threads == 1:
            work(0)
            return
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(threads) as pool:
            for f in [pool.submit(work, k) for k in range(threads)]:
                f.result()

    def _batch_lanes(self, s0s, dt, steps, every, hold, max_state, pfs, accs, ends):
        """Runs b = 0 .. B-1 of the structure, LANES at a time, the groups over threads."""
        import numba

        lib = self._lib("_batch_lanes")
        s0s = np.ascontiguousarray(s0s, dtype=float)
        pfs = np.ascontiguousarray(pfs, dtype=float)
        count = s0s.shape[0]
        if count == 0:
            return
        for a in (accs, ends):
            if not (a.flags.c_contiguous and a.dtype == np.float64):
                raise ValueError("the batch needs C-contiguous float arrays for its results")
        groups = (count + LANES - 1) // LANES
        threads = max(1, min(numba.get_num_threads(), groups))
        size = lib.fj_lanes_scratch()
        args = (count, _ptr(s0s), float(dt), int(steps), int(every), int(hold), float(max_state), _ptr(pfs),
                _ptr(accs), _ptr(ends))
        if threads == 1:
            scratch = np.empty(size)
            lib.fj_batch_lanes(0, groups, *args, _ptr(scratch))
            return
        from concurrent.futures import ThreadPoolExecutor

        taken = iter(range(groups))
        take = threading.Lock()

        def work() -> None:
            scratch = np.empty(size)
            while True:
                with take:
                    g = next(taken, None)
                if g is None:
                    return
                lib.fj_batch_lanes(g, g + 1, *args, _ptr(scratch))

        with ThreadPoolExecutor(threads) as pool:
            for f in [pool.submit(work) for _ in range(threads)]:
                f.result()


def available() -> bool:
    """Whether generated code can be compiled as C here (a compiler was found)."""
    return compiler() is not None and sys.platform != "win32"
