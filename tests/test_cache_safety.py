"""Compilation caches are safe: processes compiling at once do not corrupt them, and a stale
cache (model or code changed) is rebuilt rather than used.

Every check runs in fresh subprocesses with their own ``NUMBA_CACHE_DIR`` under ``tmp_path``,
so the user's caches (``src/flexjoint/__pycache__``) are never read or written.

What numba does (``numba/core/caching.py``, numba 0.68.1; line numbers of that file):

- Where: ``NUMBA_CACHE_DIR`` selects ``UserProvidedCacheLocator`` (l. 210-229), the first of
  the locators (l. 406-412); without it the cache sits in ``__pycache__`` beside the source.
- One index per function, ``<module>.<qualname>-<first line>.pyXY.nbi`` (l. 464-471, 567-573),
  mapping keys to data files ``...<N>.nbc``. The key is (signature, target ``magic_tuple``,
  sha256 of the bytecode ``co_code`` and of the closure cells) (``_index_key``, l. 794-812).
- Freshness: the index stores the numba version and a *source stamp*. Since numba PR #10659
  (present in 0.68.1) the stamp is the sha256 of the source file's bytes (``_hash_source_file``,
  l. 161-167, used by ``get_source_stamp`` l. 185-191; memoised on (path, mtime, size)). Older
  numba used ``(st_mtime, st_size)``. On load, a version or stamp mismatch makes the whole index
  read as empty, i.e. every entry is a miss and is recompiled and re-saved (l. 611-634).
- Writes: ``save`` re-reads the index, reuses the key's data name or picks the first unused
  ``N``, writes the index, then the data (l. 578-595). Each file goes to
  ``<file>.tmp.<uuid4[:16]>`` and is moved into place with ``os.replace`` (atomic on POSIX);
  the temp file is unlinked on error (``_open_for_write``, l. 668-687). A reader thus sees an
  old or a new file, never a torn one; a data file missing behind the index is a miss (l. 597-609).
  There is no inter-process lock (``global_compiler_lock`` in ``dispatcher.py`` l. 888 is
  per-process), so racing processes all compile and the last writer wins.

Known numba gaps (both reproduced below on toy modules as strict xfails, so a fix in numba
shows up as XPASS), and flexjoint's guard against each (``flexjoint.util.numba_cache``, imported
first by ``flexjoint/__init__.py``; section 4 proves it on flexjoint's own kernels):

- numba#1833 / #9483 (PR #8396 open): a change in a *different file* whose jitted function is
  called by a cached function is not detected; the caller's cache, which has the callee
  compiled in, stays in use. flexjoint's ``fused.py`` calls kernels from ``kernels.py`` and
  ``jets.py``. Guard: flexjoint's functions are cached through ``FlexjointCacheLocator``,
  whose source stamp is one hash over every ``.py`` file of the package, so an edit anywhere
  in flexjoint invalidates all of its cached kernels.
- Two processes first compiling *different signatures* of one function can both pick data file
  ``.1.nbc``; if their writes interleave badly the index maps one signature to the other's
  code, which a later process then loads and runs. The window (between re-reading and writing
  the index in ``save``) is short; the test forces it with file barriers at numba's own method
  boundaries. Racing the *same* signature (the common case, tested for real below) is safe:
  every racer writes the same key to the same name with equivalent contents. Guard: for
  flexjoint's caches ``save`` runs under an exclusive ``flock`` on a lock file in the cache
  directory, so the sequence cannot interleave.

A model change cannot make flexjoint's kernels stale: they take the model as data arrays
(no generated, model-specific code), so one compiled overload serves every arm.
"""

import importlib.util
import json
import os
import pickle
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

try:  # numba with PR #10659 (0.68.1 here) stamps sources by content hash (module docstring)
    from numba.core.caching import _hash_source_file  # noqa: F401

    CONTENT_STAMP = True
except ImportError:
    CONTENT_STAMP = False

TIMEOUT = 300  # seconds, per subprocess; only reached if something hangs


# ---------------------------------------------------------------------------------------------
# subprocess plumbing

def _env(cache_dir: Path) -> dict:
    env = dict(os.environ)
    for key in ("NUMBA_DISABLE_JIT", "NUMBA_CACHE_LOCATOR_CLASSES", "NUMBA_DEBUG_CACHE"):
        env.pop(key, None)
    env["NUMBA_CACHE_DIR"] = str(cache_dir)
    # CPython's own .pyc check is (mtime, size) based: a pyc would serve the *old* bytecode
    # after an edit that keeps both, hiding the edit from numba whatever its stamp is.
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _start(script: Path, args, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(script), *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> list[dict]:
    """Wait for the process; return the JSON object of each stdout line."""
    out, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 0, f"subprocess failed ({proc.returncode}):\n{err[-4000:]}"
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def _run(script: Path, args, env) -> dict:
    return _finish(_start(script, args, env))[-1]


def _race(script: Path, arg_lists, env, barrier: Path, rounds: int = 1) -> list[list[dict]]:
    """Start one process per argument list. Before each round ``r`` every process has imported
    what it needs, signals ``ready-r-*`` and waits for ``go-r``, which is created once all are
    ready, so they compile simultaneously. Returns each process's JSON lines (one per round)."""
    barrier.mkdir()
    procs = []
    try:
        for args in arg_lists:
            procs.append(_start(script, [barrier, *args], env))
        for rnd in range(rounds):
            deadline = time.monotonic() + TIMEOUT
            while len(list(barrier.glob(f"ready-{rnd}-*"))) < len(procs):
                for p in procs:
                    if p.poll() is not None:
                        _finish(p)  # reports its stderr
                        pytest.fail(f"a racer exited before barrier {rnd}")
                assert time.monotonic() < deadline, f"racers never got ready for round {rnd}"
                time.sleep(0.005)
            (barrier / f"go-{rnd}").touch()
        return [_finish(p) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()


# The barrier side of _race, shared by the worker scripts.
BARRIER_PY = r'''
import os, sys, time


def barrier_wait(barrier, rnd, tag):
    open(os.path.join(barrier, "ready-%d-%s" % (rnd, tag)), "w").close()
    deadline = time.monotonic() + 300
    while not os.path.exists(os.path.join(barrier, "go-%d" % rnd)):
        if time.monotonic() > deadline:
            sys.exit("barrier timeout")
        time.sleep(0.001)
'''

# A generic worker for the toy modules: argv = barrier dir (or "-"), module dir, module groups
# "a,b;c" (one group per round). Per group it imports the modules, waits at the barrier, calls
# every (function, args) of each module's CALLS and prints the values and, for every numba
# dispatcher of the modules, its cache hits and misses (there are no dispatchers when the JIT
# is disabled, which gives the pure-Python reference).
WORKER = BARRIER_PY + r'''
import importlib, json
barrier, moddir, groups = sys.argv[1], sys.argv[2], sys.argv[3].split(";")
sys.path.insert(0, moddir)
import numba  # noqa: F401  (its import is paid before the first barrier)
for rnd, group in enumerate(groups):
    mods = [importlib.import_module(m) for m in group.split(",")]
    if barrier != "-":
        barrier_wait(barrier, rnd, str(os.getpid()))
    values, stats = {}, {}
    for mod in mods:
        for name, args in mod.CALLS:
            values[mod.__name__ + "." + name] = getattr(mod, name)(*args)
        for name, obj in vars(mod).items():
            st = getattr(obj, "stats", None)
            if st is not None and hasattr(st, "cache_hits"):
                stats[mod.__name__ + "." + name] = {"hits": sum(st.cache_hits.values()),
                                                    "misses": sum(st.cache_misses.values())}
    print(json.dumps({"values": values, "stats": stats}), flush=True)
'''


def _module_stats(report: dict, module: str) -> tuple[int, int]:
    entries = [v for k, v in report["stats"].items() if k.startswith(module + ".")]
    assert entries, f"no dispatcher stats for {module}"
    return sum(e["hits"] for e in entries), sum(e["misses"] for e in entries)


def _check_cache_files(cache_dir: Path, module: str = "") -> int:
    """No temp files left behind; every index (of ``module``, if given) unpickles the way
    numba's ``_load_index`` reads it, holds one entry, and points at a data file that exists.
    Returns the index count. (Data files unpickle only where their module imports; the later
    cache hits load them.)"""
    import numba

    files = [p for p in cache_dir.rglob("*") if p.is_file()]
    assert not [p.name for p in files if ".tmp." in p.name], "temp files left behind"
    indexes = [p for p in files if p.suffix == ".nbi" and p.name.startswith(f"{module}." if module else "")]
    for nbi in indexes:
        with open(nbi, "rb") as f:
            version = pickle.load(f)
            _stamp, overloads = pickle.loads(f.read())
        assert version == numba.__version__
        assert len(overloads) == 1, f"{nbi.name}: {len(overloads)} entries for one signature"
        for data_name in overloads.values():
            data = nbi.parent / data_name
            assert data.is_file() and data.stat().st_size > 0, f"{nbi.name} -> missing {data_name}"
    return len(indexes)


# ---------------------------------------------------------------------------------------------
# 1. concurrent compilation of one module into one cache

RACE_MODULE = '''
from numba import njit


@njit(cache=True)
def collatz_total(n):
    total = 0
    for k in range(1, n + 1):
        m = k
        while m != 1:
            m = m // 2 if m % 2 == 0 else 3 * m + 1
            total += 1
    return total


@njit(cache=True)
def gcd_table_sum(n):
    total = 0
    for a in range(1, n + 1):
        for b in range(1, n + 1):
            x, y = a, b
            while y:
                x, y = y, x % y
            total += x
    return total


@njit(cache=True)
def _horner(x, coeffs):
    acc = 0.0
    for c in coeffs:
        acc = acc * x + c
    return acc


@njit(cache=True)
def poly_integral(a, b, m):
    coeffs = (1.0, -2.0, 0.5, 3.0)
    h = (b - a) / m
    s = 0.5 * (_horner(a, coeffs) + _horner(b, coeffs))
    for i in range(1, m):
        s += _horner(a + i * h, coeffs)
    return s * h


CALLS = [("collatz_total", (300,)), ("gcd_table_sum", (60,)), ("poly_integral", (0.0, 2.0, 1000))]
'''

N_RACERS = 4
N_ROUNDS = 3


def test_concurrent_compiles_leave_a_sound_cache(tmp_path):
    # Round r races N_RACERS processes on racemod<r>.py (same code, own file, so each round
    # starts from a cold cache for it); the racers live through all rounds so that only the
    # first pays for starting Python and numba.
    moddir = tmp_path / "mod"
    moddir.mkdir()
    mods = [f"racemod{rnd}" for rnd in range(N_ROUNDS)]
    for mod in mods:
        _write(moddir / f"{mod}.py", RACE_MODULE)
    worker = _write(tmp_path / "worker.py", WORKER)
    cache = tmp_path / "cache"
    env = _env(cache)
    # the reference: the same source run by the interpreter (numba's JIT disabled)
    ref_env = _env(tmp_path / "unused") | {"NUMBA_DISABLE_JIT": "1"}
    ref = _run(worker, ["-", moddir, "racemod0"], ref_env)
    assert ref["stats"] == {} and len(ref["values"]) == 3
    expected = {k.split(".", 1)[1]: v for k, v in ref["values"].items()}

    def values_of(report, mod):
        return {k.split(".", 1)[1]: v for k, v in report["values"].items() if k.startswith(mod + ".")}

    reports = _race(worker, [[moddir, ";".join(mods)]] * N_RACERS, env, tmp_path / "barrier",
                    rounds=N_ROUNDS)
    for rnd, mod in enumerate(mods):
        for racer in reports:
            rep = racer[rnd]
            assert values_of(rep, mod) == pytest.approx(expected, rel=1e-12), f"round {rnd}: racer result"
            assert _module_stats(rep, mod)[1] > 0, f"round {rnd}: a racer did not compile (no race)"
        # 4 dispatchers (the callee _horner included), one index each, all consistent
        assert _check_cache_files(cache, mod) == 4

    # a later process is served entirely from the cache, with the right results
    after = _run(worker, ["-", moddir, ",".join(mods)], env)
    for mod in mods:
        assert values_of(after, mod) == pytest.approx(expected, rel=1e-12)
        assert _module_stats(after, mod) == (3, 0), f"{mod}: {after['stats']}"
        assert _check_cache_files(cache, mod) == 4


# ---------------------------------------------------------------------------------------------
# 2. stale code is rebuilt

STALE_MODULE = '''
from numba import njit


@njit(cache=True)
def weighted_sum(n):
    s = 0
    for i in range(n):
        s += i * 3
    return s


CALLS = [("weighted_sum", (100,))]
'''
N = 100
VERSION_A = 3 * N * (N - 1) // 2  # the body above
VERSION_B = 5 * N * (N - 1) // 2  # after the edit: factor 5 instead of 3


def _edit_body(path: Path, new: str) -> tuple[os.stat_result, os.stat_result]:
    before = path.stat()
    text = path.read_text()
    assert "s += i * 3" in text
    path.write_text(text.replace("s += i * 3", new))
    return before, path.stat()


def _edit_resized(path: Path):
    # an ordinary edit: size changes (and mtime, set explicitly so that a coarse-grained
    # filesystem clock cannot hide it)
    before, after = _edit_body(path, "s += i * 3 + i * 2")
    assert after.st_size != before.st_size
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns + 10**10))


def _edit_same_size(path: Path):
    # the nasty case for an (mtime, size) stamp: one digit changed, size identical. Any real
    # edit, ``pip install`` or checkout rewrites the file and so moves its mtime.
    before, after = _edit_body(path, "s += i * 5")
    assert after.st_size == before.st_size
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns + 10**10))


def _edit_same_size_same_mtime(path: Path):
    # same size AND the old mtime restored: invisible to an (mtime, size) stamp (older numba;
    # the bytecode hash in the key does not help either, a constant lives in co_consts, not
    # co_code), detected by the content-hash stamp
    before, _ = _edit_body(path, "s += i * 5")
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    after = path.stat()
    assert (after.st_size, after.st_mtime_ns) == (before.st_size, before.st_mtime_ns)


STALE_EDITS = {"resized": _edit_resized, "same_size": _edit_same_size}
if CONTENT_STAMP:
    STALE_EDITS["frozen_stat"] = _edit_same_size_same_mtime


@pytest.fixture(scope="module")
def stale_cycle(tmp_path_factory):
    """One module per edit kind, all run by the same four processes: (1) compile and cache
    version A, (2) a cache hit on A (so the cache really is in use), then the edits, (3) a
    rebuild expected (misses, version B), (4) a hit on the rebuilt entry."""
    tmp = tmp_path_factory.mktemp("stale")
    moddir = tmp / "mod"
    moddir.mkdir()
    for name in STALE_EDITS:
        _write(moddir / f"{name}.py", STALE_MODULE)
    worker = _write(tmp / "worker.py", WORKER)
    env = _env(tmp / "cache")
    args = ["-", moddir, ",".join(STALE_EDITS)]
    reports = [_run(worker, args, env), _run(worker, args, env)]
    for name, edit in STALE_EDITS.items():
        edit(moddir / f"{name}.py")
    reports += [_run(worker, args, env), _run(worker, args, env)]
    return reports, tmp / "cache"


def _assert_rebuilt(stale_cycle, name: str):
    (first, second, third, fourth), cache = stale_cycle
    value = f"{name}.weighted_sum"
    assert (first["values"][value], _module_stats(first, name)) == (VERSION_A, (0, 1))
    assert second["values"][value] == VERSION_A
    assert _module_stats(second, name) == (1, 0), f"{name}: version A was not served from the cache"
    assert third["values"][value] == VERSION_B, f"{name}: stale cached code ran"
    assert _module_stats(third, name) == (0, 1), f"{name}: not recompiled"
    assert fourth["values"][value] == VERSION_B
    assert _module_stats(fourth, name) == (1, 0), f"{name}: the rebuilt entry was not reused"
    assert _check_cache_files(cache, name) == 1


def test_edited_source_is_recompiled_not_served_stale(stale_cycle):
    _assert_rebuilt(stale_cycle, "resized")
    _assert_rebuilt(stale_cycle, "same_size")


@pytest.mark.skipif(not CONTENT_STAMP, reason="this numba stamps sources by (mtime, size): "
                    "an edit keeping both is not detected (a known numba limitation)")
def test_edit_keeping_size_and_mtime_is_recompiled(stale_cycle):
    _assert_rebuilt(stale_cycle, "frozen_stat")


# ---------------------------------------------------------------------------------------------
# 3. flexjoint's kernels: concurrent compiles, cache hits, and one compiled kernel for all arms

FLEX_WORKER = BARRIER_PY + r'''
import json
import numpy as np
barrier, first = sys.argv[1], sys.argv[2]
from flexjoint.model import dynamics, kernels, presets  # kernels only: nothing from fused.py runs

arms = {"paper": presets.paper_arm(), "planar": presets.planar_two_link(),
        "puma": presets.puma560_three_links(), "random4": presets.random_arm(4, seed=11)}
order = [first] + [k for k in arms if k != first]  # the arm whose call compiles / loads
if barrier != "-":
    barrier_wait(barrier, 0, str(os.getpid()))
rng = np.random.default_rng(2024)
errors = {}
for name in order:
    arm = arms[name]
    n = getattr(arm, "rigid", arm).n
    worst = 0.0
    for _ in range(4):
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2.0, 2.0, n)
        d, h = kernels.mass_and_bias(arm, q, dq)
        d_ref, h_ref = dynamics.mass_and_bias(arm, q, dq)
        for got, ref in ((d, d_ref), (h, h_ref)):
            assert got.shape == ref.shape, (name, got.shape, ref.shape)
            worst = max(worst, float(np.linalg.norm(got - ref) / max(1.0, np.linalg.norm(ref))))
    errors[name] = worst
stats = {}
for name, obj in vars(kernels).items():
    st = getattr(obj, "stats", None)
    if st is not None and hasattr(st, "cache_hits") and obj.signatures:
        stats[name] = {"hits": sum(st.cache_hits.values()), "misses": sum(st.cache_misses.values()),
                       "signatures": len(obj.signatures)}
print(json.dumps({"errors": errors, "stats": stats}))
'''


def test_flexjoint_kernels_concurrent_compile_and_model_change(tmp_path):
    worker = _write(tmp_path / "flex_worker.py", FLEX_WORKER)
    env = _env(tmp_path / "cache")
    # two processes compile at once, one first calling with the paper arm, one with the planar arm
    reports = [lines[-1] for lines in _race(worker, [["paper"], ["planar"]], env, tmp_path / "barrier")]
    for rep in reports:
        for arm, err in rep["errors"].items():
            assert err <= 1e-12, f"racer: {arm} differs from the NumPy reference by {err:.2e}"
        assert "mass_bias_kernel" in rep["stats"], rep["stats"]
        assert sum(s["misses"] for s in rep["stats"].values()) > 0, "a racer did not compile"
    assert _check_cache_files(tmp_path / "cache") >= 1
    # only kernels.py was compiled (nothing from fused.py etc.: cheap, and the user's cache untouched)
    assert {p.name.split(".")[0] for p in (tmp_path / "cache").rglob("*.nbi")} == {"kernels"}

    # a third process, starting with yet another arm, is served from the cache (no compile) and
    # gets every arm right: the cached kernel is independent of the model it was compiled with
    third = _run(worker, ["-", "puma"], env)
    for arm, err in third["errors"].items():
        assert err <= 1e-12, f"from cache: {arm} differs from the NumPy reference by {err:.2e}"
    assert set(third["errors"]) == {"paper", "planar", "puma", "random4"}
    assert "mass_bias_kernel" in third["stats"], third["stats"]
    for name, st in third["stats"].items():
        assert st["misses"] == 0, f"{name} was recompiled: {third['stats']}"
        assert st["hits"] >= 1, f"{name} was not loaded from the cache: {third['stats']}"
        # 2-, 3- and 4-link arms all run one overload: the model is data, not compiled code
        assert st["signatures"] == 1, f"{name} has {st['signatures']} overloads"


# ---------------------------------------------------------------------------------------------
# known numba gaps (strict xfails: a fix in numba makes them XPASS and fail, so revisit then)

DEP_CALLEE = '''
from numba import njit


@njit(cache=True)
def scale(x):
    return x * 3


CALLS = [("scale", (2,))]
'''
DEP_CALLER = '''
from numba import njit
from depcallee import scale


@njit(cache=True)
def scaled_plus_one(x):
    return scale(x) + 1


CALLS = [("scaled_plus_one", (2,))]
'''


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="numba#1833/#9483: edits to a jitted callee in another file do not "
                   "invalidate the caller's cache (flexjoint is guarded: "
                   "test_flexjoint_edit_in_callee_module_recompiles_caller)")
def test_edit_in_callee_file_invalidates_caller_cache(tmp_path):
    moddir = tmp_path / "mod"
    moddir.mkdir()
    callee = _write(moddir / "depcallee.py", DEP_CALLEE)
    _write(moddir / "depcaller.py", DEP_CALLER)
    worker = _write(tmp_path / "worker.py", WORKER)
    env = _env(tmp_path / "cache")
    args = ["-", moddir, "depcallee,depcaller"]
    first = _run(worker, args, env)
    assert first["values"] == {"depcallee.scale": 6, "depcaller.scaled_plus_one": 7}
    before = callee.stat()
    callee.write_text(DEP_CALLEE.replace("x * 3", "x * 5"))
    os.utime(callee, ns=(before.st_atime_ns, before.st_mtime_ns + 10**10))
    second = _run(worker, args, env)
    assert second["values"]["depcallee.scale"] == 10  # holds: the callee's own cache is rebuilt
    assert second["values"]["depcaller.scaled_plus_one"] == 11  # fails: 7, the stale caller


SIG_MODULE = '''
from numba import njit


@njit(cache=True)
def damped(x):
    s = x
    for _ in range(10):
        s = s * 0.5 + x
    return s
'''

# Runs numba's real IndexDataCacheFile.save, with file barriers at its method boundaries forcing
# this order: A and B both re-read the (empty) index, A writes its index, B writes its index and
# data, A writes its data. Both chose "damped-...1.nbc"; the index ends up B's, the data A's.
SIG_RACER = r'''
import json, os, sys, time
from numba.core import caching
barrier, role, moddir = sys.argv[1], sys.argv[2], sys.argv[3]
sys.path.insert(0, moddir)

def touch(name):
    open(os.path.join(barrier, name), "w").close()

def wait(name):
    deadline = time.monotonic() + 120
    while not os.path.exists(os.path.join(barrier, name)):
        if time.monotonic() > deadline:
            sys.exit("timeout waiting for " + name)
        time.sleep(0.001)

cls = caching.IndexDataCacheFile
orig_save, orig_load, orig_sidx, orig_sdat = cls.save, cls._load_index, cls._save_index, cls._save_data
state = {"saving": False}

def save(self, key, data):
    state["saving"] = True
    return orig_save(self, key, data)

def load_index(self):
    out = orig_load(self)
    if state["saving"]:
        touch("loaded-" + role); wait("loaded-A"); wait("loaded-B")
    return out

def save_index(self, overloads):
    if role == "B":
        wait("index-A")
    orig_sidx(self, overloads)
    if role == "A":
        touch("index-A")

def save_data(self, name, data):
    if role == "A":
        wait("done-B")
    orig_sdat(self, name, data)
    if role == "B":
        touch("done-B")

cls.save, cls._load_index, cls._save_index, cls._save_data = save, load_index, save_index, save_data
import sigmod
touch("ready-0-" + role)
wait("go-0")
x = 3 if role == "A" else 2.5  # A compiles (int64,), B (float64,)
print(json.dumps({"value": sigmod.damped(x), "expected": sigmod.damped.py_func(x)}))
'''

SIG_LOADER = r'''
import json, sys
sys.path.insert(0, sys.argv[1])
import sigmod
print(json.dumps({repr(x): [sigmod.damped(x), sigmod.damped.py_func(x)] for x in (2.5, 3)}))
'''


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="numba: concurrent first compiles of different signatures can map one "
                   "signature's index entry to the other's data file (no lock in save; "
                   "flexjoint is guarded: test_flexjoint_interleaved_saves_keep_each_signature)")
def test_interleaved_saves_of_two_signatures_do_not_swap_code(tmp_path):
    moddir = tmp_path / "mod"
    moddir.mkdir()
    _write(moddir / "sigmod.py", SIG_MODULE)
    racer = _write(tmp_path / "sig_racer.py", SIG_RACER)
    loader = _write(tmp_path / "sig_loader.py", SIG_LOADER)
    env = _env(tmp_path / "cache")
    for (rep,) in _race(racer, [["A", moddir], ["B", moddir]], env, tmp_path / "barrier"):
        assert rep["value"] == rep["expected"]  # holds: each racer runs its own fresh compile
    assert _check_cache_files(tmp_path / "cache") == 1  # holds: the files themselves are sound
    loaded = _run(loader, [moddir], env)
    for x, (got, want) in loaded.items():
        assert got == want, f"damped({x}) from the cache = {got}, expected {want}"  # 2.5 fails


# ---------------------------------------------------------------------------------------------
# 4. flexjoint's guards against both gaps (flexjoint.util.numba_cache), on flexjoint's own files

def _package_dir() -> Path:
    spec = importlib.util.find_spec("flexjoint")  # locates the package without importing it
    return Path(spec.origin).parent


def _package_copy(tmp_path: Path) -> Path:
    """A copy of the flexjoint package (sources only) in ``tmp_path/pkg``; returns its package
    directory. The real sources are never edited."""
    dest = tmp_path / "pkg" / "flexjoint"
    shutil.copytree(_package_dir(), dest, ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]", "*.pyc"))
    return dest


def _copy_env(cache_dir: Path, copy: Path) -> dict:
    env = _env(cache_dir)
    env["PYTHONPATH"] = os.pathsep.join([str(copy.parent), *filter(None, [env.get("PYTHONPATH")])])
    return env


# Probes appended to the copy: a caller in fused.py, its callees in kernels.py and jets.py (the
# real dependency structure), cached like every flexjoint kernel. Only the callees get edited.
KERNELS_PROBE = '''

import numba as _probe_numba


@_probe_numba.njit(cache=True)
def _cache_probe_scale(x):
    return x * 3
'''
JETS_PROBE = '''

import numba as _probe_numba


@_probe_numba.njit(cache=True)
def _cache_probe_shift(x):
    return x + 100
'''
FUSED_PROBE = '''

import numba as _probe_numba

from ..model.jets import _cache_probe_shift
from ..model.kernels import _cache_probe_scale


@_probe_numba.njit(cache=True)
def _cache_probe(x):
    return _cache_probe_shift(_cache_probe_scale(x))
'''

PROBE_WORKER = r'''
import json
import flexjoint.engine.fused as fused
probe = fused._cache_probe
value = probe(2)
st = probe.stats
print(json.dumps({"file": fused.__file__, "value": value, "hits": sum(st.cache_hits.values()),
                  "misses": sum(st.cache_misses.values()),
                  "locator": type(probe._cache._impl.locator).__name__}))
'''


def _edit_copy(path: Path, old: str, new: str):
    text = path.read_text()
    assert text.count(old) == 1, f"{path.name}: {old!r} not found once"
    before = path.stat()
    path.write_text(text.replace(old, new))
    # keep size and mtime: only the content tells (the stamp is a content hash)
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert path.stat().st_size == before.st_size


def test_flexjoint_edit_in_callee_module_recompiles_caller(tmp_path):
    copy = _package_copy(tmp_path)
    for name, probe in (("model/kernels.py", KERNELS_PROBE), ("model/jets.py", JETS_PROBE), ("engine/fused.py", FUSED_PROBE)):
        with open(copy / name, "a") as f:
            f.write(probe)
    worker = _write(tmp_path / "probe_worker.py", PROBE_WORKER)
    env = _copy_env(tmp_path / "cache", copy)

    def run():
        rep = _run(worker, [], env)
        assert Path(rep["file"]).resolve() == (copy / "engine" / "fused.py").resolve(), "imported the wrong flexjoint"
        assert rep["locator"] == "FlexjointCacheLocator"
        return rep["value"], (rep["hits"], rep["misses"])

    assert run() == (2 * 3 + 100, (0, 1))  # compiled and saved
    assert run() == (2 * 3 + 100, (1, 0)), "the caller was not served from the cache"
    _edit_copy(copy / "model" / "kernels.py", "return x * 3", "return x * 5")  # a callee file, not fused.py
    assert run() == (2 * 5 + 100, (0, 1)), "stale caller after editing kernels.py"
    _edit_copy(copy / "model" / "jets.py", "return x + 100", "return x + 200")
    assert run() == (2 * 5 + 200, (0, 1)), "stale caller after editing jets.py"


# Two processes compile different signatures of flexjoint's kernels.arm_block at once. File
# barriers at numba's method boundaries force the bad order of test_interleaved_saves_...: both
# re-read the (empty) index, A writes its index, B writes its index and data, A its data.
# The pairing waits are bounded: with flexjoint's lock, the second saver is blocked in the
# lock (it has signalled "saving", outside the lock) and never shows up while the first holds
# it, so the first one goes on alone after PAIR_TIMEOUT; without the lock both pair at once
# (and were one to time out anyway, both would still pick ".1.nbc": an entry is lost).
FLEX_SIG_RACER = r'''
import json, os, sys, time
from numba.core import caching
barrier, role = sys.argv[1], sys.argv[2]
other = "B" if role == "A" else "A"
PAIR_TIMEOUT = 1.0

def touch(name):
    open(os.path.join(barrier, name), "w").close()

def wait(name, timeout=120.0, required=True):
    deadline = time.monotonic() + timeout
    while not os.path.exists(os.path.join(barrier, name)):
        if time.monotonic() > deadline:
            if required:
                sys.exit("timeout waiting for " + name)
            return False
        time.sleep(0.001)
    return True

cls = caching.IndexDataCacheFile
orig_overload = caching.Cache.save_overload
orig_load, orig_sidx, orig_sdat = cls._load_index, cls._save_index, cls._save_data
state = {"saving": False, "paired": False}

def save_overload(self, sig, data):  # before any lock flexjoint takes around the cache file
    state["saving"] = True
    touch("saving-" + role)
    return orig_overload(self, sig, data)

def load_index(self):
    out = orig_load(self)
    if state["saving"]:
        touch("loaded-" + role)
        wait("saving-" + other)  # the other racer has compiled and is saving too
        state["paired"] = wait("loaded-" + other, PAIR_TIMEOUT, required=False)
    return out

def save_index(self, overloads):
    if role == "B" and state["paired"]:
        wait("index-A")
    orig_sidx(self, overloads)
    if role == "A":
        touch("index-A")

def save_data(self, name, data):
    if role == "A" and state["paired"]:
        wait("done-B")
    orig_sdat(self, name, data)
    if role == "B":
        touch("done-B")

caching.Cache.save_overload = save_overload
cls._load_index, cls._save_index, cls._save_data = load_index, save_index, save_data
from flexjoint.model import kernels
touch("ready-0-" + role)
wait("go-0")
x = 1 if role == "A" else 0.75  # A compiles (int64,), B (float64,)
print(json.dumps({"value": kernels.arm_block(x), "expected": kernels.arm_block.py_func(x),
                  "paired": state["paired"]}))
'''

FLEX_SIG_LOADER = r'''
import json
from flexjoint.model import kernels
f = kernels.arm_block
values = {repr(x): [f(x), f.py_func(x)] for x in (1, 0.75)}
print(json.dumps({"values": values, "hits": sum(f.stats.cache_hits.values()),
                  "misses": sum(f.stats.cache_misses.values())}))
'''


def test_flexjoint_interleaved_saves_keep_each_signature(tmp_path):
    racer = _write(tmp_path / "flex_sig_racer.py", FLEX_SIG_RACER)
    loader = _write(tmp_path / "flex_sig_loader.py", FLEX_SIG_LOADER)
    cache = tmp_path / "cache"
    env = _env(cache)
    reports = [lines[-1] for lines in _race(racer, [["A"], ["B"]], env, tmp_path / "barrier")]
    for rep in reports:
        assert rep["value"] == rep["expected"]  # each racer runs its own fresh compile
    # the second saver found the first one's files (it waited for the lock, then paired)
    assert sum(rep["paired"] for rep in reports) == 1, reports

    (nbi,) = cache.rglob("kernels.arm_block-*.nbi")
    assert (nbi.parent / "flexjoint-numba-cache.lock").is_file()
    with open(nbi, "rb") as f:
        pickle.load(f)
        _stamp, overloads = pickle.loads(f.read())
    assert len(overloads) == 2, f"one signature's entry was lost: {overloads}"
    assert len(set(overloads.values())) == 2, f"two signatures share one data file: {overloads}"
    assert not [p.name for p in cache.rglob("*") if ".tmp." in p.name], "temp files left behind"

    loaded = _run(loader, [], env)
    for x, (got, want) in loaded["values"].items():
        assert got == want, f"arm_block({x}) from the cache = {got}, expected {want}"
    assert (loaded["hits"], loaded["misses"]) == (2, 0), loaded


INSPECT_WORKER = r'''
import gc, importlib, json, os, pkgutil, sys, warnings
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import flexjoint
    for info in pkgutil.walk_packages(flexjoint.__path__, "flexjoint."):
        importlib.import_module(info.name)
from flexjoint.util import numba_cache as _numba_cache
from numba.core.dispatcher import Dispatcher

def describe(disp):
    cache = disp._cache
    impl = getattr(cache, "_impl", None)
    cache_file = getattr(cache, "_cache_file", None)
    return {"name": disp.py_func.__qualname__, "module": disp.py_func.__module__,
            "file": os.path.realpath(disp.py_func.__code__.co_filename),
            "cache": type(cache).__name__,
            "locator": type(getattr(impl, "locator", None)).__name__,
            "locked": bool(getattr(getattr(cache_file, "save", None), "flexjoint_locked", False)),
            "save_overridden": "save" in vars(cache_file) if cache_file is not None else False,
            "cache_path": getattr(cache, "cache_path", None)}

flex = [describe(o) for o in gc.get_objects() if isinstance(o, Dispatcher)]

# an edit of any one file of a copy of the package changes its stamp, and so does a new module
copy = sys.argv[2]
base = _numba_cache.source_stamp(copy)
unstamped = [] if _numba_cache.source_stamp(copy) == base else ["<not deterministic>"]
for path in _numba_cache.package_sources(copy):
    text = path.read_bytes()
    path.write_bytes(text + b"\n#")
    if _numba_cache.source_stamp(copy) == base:
        unstamped.append(path.name)
    path.write_bytes(text)
# a new module is stamped once compiled code can reach it, not before
new_module = os.path.join(copy, "control", "new_module.py")
with open(new_module, "w") as f:
    f.write("X = 1\n")
unreachable_new_changes_stamp = _numba_cache.source_stamp(copy) != base
kernels_py = os.path.join(copy, "model", "kernels.py")
kernels_text = open(kernels_py).read()
with open(kernels_py, "w") as f:
    f.write(kernels_text + "\nfrom ..control.new_module import X as _X\n")
reached = _numba_cache.source_stamp(copy)
with open(new_module, "w") as f:
    f.write("X = 2\n")
if _numba_cache.source_stamp(copy) == reached:
    unstamped.append("control/new_module.py (imported by kernels.py)")
with open(kernels_py, "w") as f:
    f.write(kernels_text)
os.remove(new_module)
# edits of modules no compiled code reaches leave the stamp alone
outside = {}
for rel in (os.path.join("cli", "main.py"), os.path.join("studies", "reproduce.py"), os.path.join("studies", "sweep", "runner.py")):
    path = os.path.join(copy, rel)
    text = open(path).read()
    with open(path, "w") as f:
        f.write(text + "\n#")
    outside[rel] = _numba_cache.source_stamp(copy) != base
    with open(path, "w") as f:
        f.write(text)
# the namespaces compiled code sees: each stamped module's globals that come from flexjoint
names_seen = {}
for name, mod in list(sys.modules.items()):
    if name.split(".")[0] != "flexjoint" or not getattr(mod, "__file__", None):
        continue
    refs = set()
    for value in vars(mod).values():
        src = getattr(value, "__file__", None) if isinstance(value, type(sys)) else None
        owner = sys.modules.get(getattr(value, "__module__", "") or "")
        src = src or getattr(owner, "__file__", None)
        if src and os.path.realpath(src).startswith(os.path.realpath(str(_numba_cache.PACKAGE_DIR))):
            refs.add(os.path.realpath(src))
    names_seen[os.path.realpath(mod.__file__)] = sorted(refs)
edited = len(_numba_cache.package_sources(copy))
# a foreign (non-flexjoint) cached function, compiled in the same process
sys.path.insert(0, sys.argv[1])
import foreignmod
foreignmod.triple(2)
ours = [str(w.message) for w in caught if issubclass(w.category, _numba_cache.CacheSafetyWarning)]
print(json.dumps({"active": _numba_cache.ACTIVE, "warnings": ours, "package_dir": str(_numba_cache.PACKAGE_DIR),
                  "unstamped": unstamped, "edited": edited, "outside": outside,
                  "unreachable_new_changes_stamp": unreachable_new_changes_stamp, "namespaces": names_seen,
                  "sources": [str(p) for p in _numba_cache.package_sources()],
                  "flex": flex, "foreign": describe(foreignmod.triple)}))
'''

FOREIGN_MODULE = '''
from numba import njit


@njit(cache=True)
def triple(x):
    return 3 * x
'''


def test_flexjoint_stamp_covers_every_compiled_module(tmp_path):
    moddir = tmp_path / "mod"
    moddir.mkdir()
    _write(moddir / "foreignmod.py", FOREIGN_MODULE)
    worker = _write(tmp_path / "inspect_worker.py", INSPECT_WORKER)
    copy = _package_copy(tmp_path)
    rep = _run(worker, [moddir, copy], _env(tmp_path / "cache"))
    assert rep["active"] and rep["warnings"] == [], rep["warnings"]
    package = Path(rep["package_dir"])
    assert package.resolve() == _package_dir().resolve()
    # the stamped files: the compiled modules and everything their namespaces reach (checked
    # below against the live module globals, an independent listing); not the CLI or sweeps
    every_py = sorted(os.path.realpath(os.path.join(d, f)) for d, _, fs in os.walk(package)
                      for f in fs if f.endswith(".py"))
    stamped = {os.path.realpath(p) for p in rep["sources"]}
    assert stamped <= set(every_py)
    rel = {os.path.relpath(p, package) for p in stamped}
    assert {os.path.join("model", "kernels.py"), os.path.join("model", "jets.py"), os.path.join("engine", "fused.py"),
            os.path.join("model", "arm.py"), "__init__.py", os.path.join("util", "numba_cache.py")} <= rel, rel
    assert not rel & {os.path.join("cli", "main.py"), os.path.join("studies", "reproduce.py"),
                      os.path.join("studies", "sweep", "runner.py")}, rel
    closure = set()
    todo = [p for p in stamped if os.path.basename(p) in ("kernels.py", "jets.py", "fused.py")]
    while todo:
        p = todo.pop()
        if p not in closure:
            closure.add(p)
            todo += rep["namespaces"].get(p, [])
    assert closure <= stamped, f"reached by compiled modules but not stamped: {sorted(closure - stamped)}"

    flex = [d for d in rep["flex"] if d["module"].split(".")[0] == "flexjoint"]
    files = {Path(d["file"]).name for d in flex}
    assert {"kernels.py", "jets.py", "fused.py"} <= files, files  # found the compiled modules
    assert len(flex) == len(rep["flex"]), "compiled functions from elsewhere in a flexjoint-only process"
    for d in flex:
        assert d["file"] in stamped, f"{d['name']}: source {d['file']} not stamped"
        assert d["cache"] == "FunctionCache", f"{d['name']} is not cached: {d['cache']}"
        assert d["locator"] == "FlexjointCacheLocator", f"{d['name']}: {d['locator']}"
        assert d["locked"], f"{d['name']}: its saves are not locked"
    # a module outside flexjoint keeps numba's own locator and unlocked save, and gets no lock file
    foreign = rep["foreign"]
    assert foreign["locator"] == "UserProvidedCacheLocator" and not foreign["save_overridden"], foreign
    assert list(Path(foreign["cache_path"]).glob("foreignmod.triple-*.nbi")), "the foreign function was not cached"
    assert not list(Path(foreign["cache_path"]).glob("*.lock"))

    # an edit of any one stamped file changes the stamp (checked on a copy); a new module
    # counts once compiled code imports it; edits outside leave the compiled code cached
    assert rep["unstamped"] == [], f"edits not seen by the stamp: {rep['unstamped']}"
    assert rep["edited"] == len(stamped)
    assert not rep["unreachable_new_changes_stamp"]
    assert rep["outside"] == {os.path.join("cli", "main.py"): False, os.path.join("studies", "reproduce.py"): False,
                              os.path.join("studies", "sweep", "runner.py"): False}


# If numba's internals are not as flexjoint.util.numba_cache expects, importing flexjoint warns once
# and numba's default caching applies; nothing breaks. Each mode runs in its own process.
FALLBACK_WORKER = r'''
import json, sys, warnings
from numba.core import caching
mode = sys.argv[1]
if mode == "no_locator_base":  # the locator interface is gone
    del caching._CacheLocator
elif mode == "locator_tuple":  # the locator list is not a list
    caching.CacheImpl._locator_classes = tuple(caching.CacheImpl._locator_classes)
elif mode == "no_cache_path":  # a cache without the attributes the lock needs
    caching.Cache.cache_path = property(lambda self: None)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from flexjoint.model import kernels
    value = kernels.arm_block(0.75)
from flexjoint.util.numba_cache import CacheSafetyWarning
cache = kernels.arm_block._cache
print(json.dumps({"warnings": [str(w.message) for w in caught if issubclass(w.category, CacheSafetyWarning)],
                  "value": value, "expected": kernels.arm_block.py_func(0.75),
                  "misses": sum(kernels.arm_block.stats.cache_misses.values()),
                  "locator": type(cache._impl.locator).__name__,
                  "locked": "save" in vars(cache._cache_file)}))
'''


def test_flexjoint_cache_guard_degrades_to_numba_defaults(tmp_path):
    worker = _write(tmp_path / "fallback_worker.py", FALLBACK_WORKER)
    # mode: (the locator in use, saves locked?); each mode warns exactly once
    modes = {"no_locator_base": ("UserProvidedCacheLocator", False),
             "locator_tuple": ("UserProvidedCacheLocator", False),
             "no_cache_path": ("FlexjointCacheLocator", False)}
    procs = {mode: _start(worker, [mode], _env(tmp_path / f"cache-{mode}")) for mode in modes}
    try:
        reports = {mode: _finish(proc)[-1] for mode, proc in procs.items()}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    for mode, rep in reports.items():
        assert len(rep["warnings"]) == 1, f"{mode}: {rep['warnings']}"
        assert rep["value"] == rep["expected"] and rep["misses"] == 1, f"{mode}: {rep}"
        assert (rep["locator"], rep["locked"]) == modes[mode], f"{mode}: {rep}"
