"""Make numba's on-disk cache safe for flexjoint's compiled kernels.

flexjoint compiles its inner loop with ``@njit(cache=True)`` (``kernels.py``, ``jets.py``,
``fused.py``; ``fused.py`` calls functions of the other two). numba's cache has two gaps that
matter for such a package, and this module closes both, for flexjoint's own functions only.
``flexjoint/__init__.py`` imports it before anything else, so it is active before any
flexjoint decorator runs (``import flexjoint.model.kernels`` runs ``__init__.py`` first).

**Gap 1: an edited callee leaves its caller stale** (numba#1833, numba#9483; PR #8396 is
still open). numba compiles a jitted callee, and the globals it reads, into the caller's
machine code, but stamps the caller's cache index with the caller's own source file only:
``_SourceFileBackedLocatorMixin.get_source_stamp`` hashes ``self._py_file``
(``_hash_source_file``; ``(st_mtime, st_size)`` before numba PR #10659), and
``IndexDataCacheFile._load_index`` discards an index only when that stamp has changed. After
an edit of ``kernels.py`` or ``jets.py`` alone, ``fused.py``'s cached code, with the old
kernels compiled in, would go on being loaded and run.

*Fix:* :class:`FlexjointCacheLocator`, put at the front of numba's locator list
(``CacheImpl._locator_classes``; ``_CacheImpl`` in older numba), answers only for functions
whose source file lies in this package's directory; for any other function its
``from_function`` returns ``None`` and numba's own chain proceeds unchanged. It delegates the
cache *directory* and file names to the locator numba itself would have picked (in numba's
order: ``NUMBA_CACHE_DIR``, the in-tree ``__pycache__``, the user-wide cache directory), and
replaces only the source stamp: :func:`source_stamp`, one sha256 over the files of
:func:`package_sources`: every module that defines compiled code, the package's ``__init__.py``,
this module, and, transitively, every flexjoint module any of them imports (found by reading
their import statements, function-level ones included). An edit of any of those files
invalidates all of flexjoint's cached kernels, so no callee and no global a kernel freezes in
can be missed; an edit of a module no compiled code can reach (the CLI, reports, plots,
sweeps) does not cost a recompile. The stamp is computed once per process, when the first
flexjoint kernel is decorated, so it describes the sources this process imported.

**Gap 2: racing saves of different signatures can swap code.** ``IndexDataCacheFile.save``
re-reads the index (``_load_index``), picks the first data file name ``<base>.<N>.nbc`` that
no entry uses, writes the index (``_save_index``), then the data (``_save_data``). Each write
is atomic (``_open_for_write``: a temporary file, then ``os.replace``), but nothing serialises
the sequence across processes (``global_compiler_lock`` is per process). Two processes saving
*different* signatures of one function at once can both pick ``.1.nbc``; interleaved badly,
the index maps one signature to the other's machine code, which every later process loads.

*Fix:* for caches whose locator is a :class:`FlexjointCacheLocator`, the cache file's
``save`` (the whole re-read, pick, write-index, write-data sequence) runs under an exclusive
lock on :data:`LOCK_NAME` in the cache directory (:func:`cache_lock`). The override is set on
the cache file *instance*, by a thin wrapper around numba's ``Cache.__init__`` that does
nothing for other packages' caches. Loads take no lock: every file is replaced atomically,
and a save under the lock never gives a data file name in use to another signature.

Notes
-----
numba internals relied on: ``numba.core.caching._CacheLocator`` (the locator interface),
``CacheImpl._locator_classes``, ``Cache.__init__`` and, on a cache, ``_impl.locator``,
``cache_path`` and ``_cache_file.save``. If one is missing or not as expected (a future
numba), a :class:`CacheSafetyWarning` is issued once and numba's default behaviour stays in
place; importing flexjoint never fails because of this module.

Locking: ``fcntl.flock`` on POSIX (blocking; the lock goes with the process if it dies). On
Windows, which has no ``fcntl``, ``msvcrt.locking`` on the lock file's first byte, polled
for up to ten minutes. A lock file that cannot be opened or locked (say, on a file system without
``flock``), or a platform with neither module, means numba's unlocked save, with one warning.

``NUMBA_CACHE_LOCATOR_CLASSES``, if set, replaces numba's locator list and so bypasses the
locator (and with it the lock) unless it names
``flexjoint.util.numba_cache.FlexjointCacheLocator`` (which then still takes the cache directory
from numba's default list); a warning says so.

Not covered: a process still running an *older* flexjoint source, sharing the cache
directory with a newer one, may rewrite a data file while a process of the newer source is
between reading the index and reading that data file (numba has the same window); and an
explicit ``dispatcher._cache.flush()`` is not locked.

References
----------
- numba#1833, "Caching issue : functions in different modules",
  https://github.com/numba/numba/issues/1833
- numba#9483, "Numba Cache is Unaware of Imports" (closed as a duplicate of #1833),
  https://github.com/numba/numba/issues/9483
- numba PR #8396, "Extend cache invalidation to include changes in other files (take 2)",
  https://github.com/numba/numba/pull/8396
- numba#10128, a related cross-process cache race (GUFuncs), for which numba's developers
  suggested a file lock, https://github.com/numba/numba/issues/10128
- ``numba/core/caching.py`` (0.68.1): ``_CacheLocator``, ``_SourceFileBackedLocatorMixin``,
  ``_hash_source_file``, ``CacheImpl.__init__``, ``IndexDataCacheFile.save``, ``_load_index``,
  ``_save_index``, ``_save_data``, ``_open_for_write``, ``Cache.__init__``.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import os
import re
import time
import warnings
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None
try:
    import msvcrt
except ImportError:  # POSIX
    msvcrt = None

__all__ = ["ACTIVE", "CacheSafetyWarning", "FlexjointCacheLocator", "LOCK_NAME", "PACKAGE_DIR", "cache_lock",
           "install", "package_sources", "source_stamp"]

#: The package whose functions get the safe cache: flexjoint, two folders above this file.
PACKAGE_DIR = Path(__file__).resolve().parent.parent
#: Name of the lock file, one per cache directory.
LOCK_NAME = "flexjoint-numba-cache.lock"
_WINDOWS_LOCK_TIMEOUT = 600.0  # seconds; msvcrt.locking cannot block indefinitely


class CacheSafetyWarning(RuntimeWarning):
    """flexjoint's numba cache protection is (partly) inactive; numba's defaults apply."""


_warned: set[str] = set()


def _warn_once(key: str, message: str) -> None:
    if key not in _warned:
        _warned.add(key)
        warnings.warn(f"flexjoint numba cache: {message}", CacheSafetyWarning, stacklevel=3)


# ---------------------------------------------------------------------------------------------
# (a) the source stamp: the compiled modules and everything they import

_COMPILERS = {"njit", "jit", "vectorize", "guvectorize", "cfunc", "stencil"}
_COMPILER_NAME = re.compile(rb"\b(" + b"|".join(sorted(n.encode() for n in _COMPILERS)) + rb")\b")


def _defines_compiled(tree: ast.Module) -> bool:
    """Does the module compile code: a numba decorator, or a call such as ``njit(f)``?"""
    for node in ast.walk(tree):
        target = node.func if isinstance(node, ast.Call) else node
        if isinstance(target, ast.Attribute) and target.attr in _COMPILERS:
            return True
        if isinstance(target, ast.Name) and target.id in _COMPILERS:
            return True
    return False


def _imported(path: Path, tree: ast.Module, root: Path) -> set[Path]:
    """The package's files that ``path`` imports, anywhere in its body (function-level too)."""
    package = path.parent
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package
            for _ in range(node.level - 1):
                base = base.parent
            stem = base.joinpath(*node.module.split(".")) if node.module else base
            candidates = [stem.with_suffix(".py"), stem / "__init__.py"]
            candidates += [stem / f"{alias.name}.py" for alias in node.names]
            candidates += [stem / alias.name / "__init__.py" for alias in node.names]
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            top = root.name
            candidates = []
            for name in names:
                parts = name.split(".")
                if parts[0] == top:
                    stem = root.joinpath(*parts[1:])
                    candidates += [stem.with_suffix(".py"), stem / "__init__.py"]
        else:
            continue
        found |= {c for c in candidates if c.is_file()}
    # importing a module of a subpackage runs every __init__ above it, up to flexjoint's own
    folder = package.parent if path.name == "__init__.py" else package
    while folder != root and root in folder.parents:
        if (folder / "__init__.py").is_file():
            found.add(folder / "__init__.py")
        folder = folder.parent
    return found


def package_sources(package_dir: str | os.PathLike = PACKAGE_DIR) -> list[Path]:
    """The files compiled code can depend on, in a fixed order.

    These are the modules that define compiled functions, this module and the package's
    ``__init__.py``, and, transitively, every package module any of them imports (at the top
    or inside a function). A compiled function can only call compiled functions and freeze in
    globals that its module's namespace reaches, and that namespace is built by these imports.
    """
    root = Path(package_dir)
    files = {p: None for p in sorted(root.rglob("*.py")) if p.is_file()}
    trees: dict[Path, ast.Module | None] = {}

    def tree(path: Path) -> ast.Module | None:
        if path not in trees:
            try:
                trees[path] = ast.parse(files[path], filename=str(path))
            except SyntaxError:
                trees[path] = None  # an unparsable file cannot be ruled out: stamp it
        return trees[path]

    for path in files:
        files[path] = path.read_bytes()
    # only a file that names a compiler can define compiled code: parse those, and what they import
    todo = [p for p, data in files.items() if _COMPILER_NAME.search(data) and (tree(p) is None or _defines_compiled(tree(p)))]
    todo += [root / "__init__.py", Path(__file__).resolve()]
    todo = [p for p in todo if p in files]
    seen: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        if tree(path) is not None:
            todo += [p for p in _imported(path, tree(path), root) if p in files and p not in seen]
    return sorted(seen, key=lambda p: p.relative_to(root).as_posix())


def source_stamp(package_dir: str | os.PathLike = PACKAGE_DIR) -> str:
    """sha256 (hex) over the relative path and contents of every file of :func:`package_sources`."""
    root = Path(package_dir)
    files = package_sources(root)
    if not files:
        raise FileNotFoundError(f"no Python sources under {root}")
    digest = hashlib.sha256()
    for path in files:
        data = path.read_bytes()
        name = path.relative_to(root).as_posix().encode()
        digest.update(b"%d:%s\0%d:" % (len(name), name, len(data)))
        digest.update(data)
    return digest.hexdigest()


@functools.lru_cache(maxsize=None)
def _process_stamp(package_dir: Path) -> str:
    # once per process: the stamp of the sources this process imported (see module docstring),
    # and whether multiply-adds are fused (FLEXJOINT_FMA can change it without a source edit)
    from .fma import FUSED

    return source_stamp(package_dir) + ("+fma" if FUSED else "")


def _in_package(py_file: str) -> bool:
    try:
        return Path(py_file).resolve().is_relative_to(PACKAGE_DIR)
    except (OSError, ValueError, TypeError):
        return False


try:
    from numba.core import caching as _caching

    _LocatorBase = _caching._CacheLocator
except Exception:  # numba missing or reorganised: install() warns and does nothing
    _caching = None
    _LocatorBase = object


def _impl_class():
    return getattr(_caching, "CacheImpl", None) or getattr(_caching, "_CacheImpl", None)


class FlexjointCacheLocator(_LocatorBase):
    """Cache locator for functions defined in flexjoint's own modules.

    Where the cache lives and how its files are named come from the locator numba would have
    used (``delegate``); the source stamp is the package-wide :func:`source_stamp`.
    """

    def __init__(self, delegate, py_func, py_file):
        self._delegate = delegate
        self._py_file = py_file  # numba reads it for its "cannot cache" warning
        self._lineno = py_func.__code__.co_firstlineno

    def ensure_cache_path(self):
        self._delegate.ensure_cache_path()

    def get_cache_path(self):
        return self._delegate.get_cache_path()

    def get_disambiguator(self):
        return self._delegate.get_disambiguator()

    def get_source_stamp(self):
        try:
            return _process_stamp(PACKAGE_DIR)
        except (OSError, ValueError) as exc:  # e.g. sources not on a plain file system
            _warn_once("stamp", f"cannot hash the package sources ({exc}); a kernel's cache is "
                       "stamped by its own file only (numba's default)")
            return self._delegate.get_source_stamp()

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _in_package(py_file):
            return None
        try:
            for other in getattr(_impl_class(), "_locator_classes", ()):
                if isinstance(other, type) and issubclass(other, FlexjointCacheLocator):
                    continue
                delegate = other.from_function(py_func, py_file)
                if delegate is not None:
                    return cls(delegate, py_func, py_file)
        except Exception as exc:  # let numba's own chain decide, as without this module
            _warn_once("locate", f"cannot delegate to numba's locators ({exc!r}): numba's defaults apply")
        return None  # numba's chain goes on (and, finding nothing either, raises its own error)


# ---------------------------------------------------------------------------------------------
# (b) one save at a time per cache directory, across processes

def _lock_fd(fd: int) -> None:
    if fcntl is not None:
        fcntl.flock(fd, fcntl.LOCK_EX)  # blocks; released on unlock or close, also if we die
    elif msvcrt is not None:
        os.lseek(fd, 0, os.SEEK_SET)
        deadline = time.monotonic() + _WINDOWS_LOCK_TIMEOUT
        while True:
            try:
                msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.01)


def _unlock_fd(fd: int) -> None:
    if fcntl is not None:
        fcntl.flock(fd, fcntl.LOCK_UN)
    elif msvcrt is not None:
        os.lseek(fd, 0, os.SEEK_SET)
        msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)


@contextlib.contextmanager
def cache_lock(cache_dir: str | os.PathLike):
    """Hold the exclusive lock of ``cache_dir``; without a usable lock, run unlocked (warned once)."""
    if fcntl is None and msvcrt is None:
        _warn_once("nolock", "no fcntl or msvcrt on this platform: saves are not locked")
        yield
        return
    path = os.path.join(cache_dir, LOCK_NAME)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        _warn_once("lockopen", f"cannot open the lock file {path!r} ({exc}): saving unlocked")
        yield
        return
    try:
        try:
            _lock_fd(fd)
            locked = True
        except OSError as exc:
            _warn_once("locktake", f"cannot lock {path!r} ({exc}): saving unlocked")
            locked = False
        try:
            yield
        finally:
            if locked:
                with contextlib.suppress(OSError):
                    _unlock_fd(fd)
    finally:
        os.close(fd)


def _install_locked_save(cache) -> None:
    """Serialise the cache file's ``save`` of one flexjoint function (instance-level override)."""
    cache_file = getattr(cache, "_cache_file", None)
    save = getattr(cache_file, "save", None)
    cache_dir = getattr(cache, "cache_path", None)
    if not callable(save) or not isinstance(cache_dir, str):
        _warn_once("cachefile", "numba's Cache has no _cache_file.save / cache_path as expected: "
                   "saves are not locked")
        return

    @functools.wraps(save)
    def locked_save(key, data):
        with cache_lock(cache_dir):
            return save(key, data)

    locked_save.flexjoint_locked = True
    cache_file.save = locked_save


def _wrap_cache_init(cache_cls) -> None:
    original = cache_cls.__init__
    if getattr(original, "flexjoint_wrapped", False):
        return

    @functools.wraps(original)
    def __init__(self, *args, **kwargs):
        original(self, *args, **kwargs)
        try:
            locator = getattr(getattr(self, "_impl", None), "locator", None)
            if isinstance(locator, FlexjointCacheLocator):
                _install_locked_save(self)
        except Exception as exc:  # never break numba caching because of this
            _warn_once("hook", f"could not install the save lock ({exc!r}): saves are not locked")

    __init__.flexjoint_wrapped = True
    cache_cls.__init__ = __init__


# ---------------------------------------------------------------------------------------------

def install() -> bool:
    """Register :class:`FlexjointCacheLocator` and the save lock with numba (idempotent).

    Returns True if both are in effect; otherwise warns once and leaves numba's defaults.
    """
    if _caching is None:
        _warn_once("import", "numba.core.caching._CacheLocator not found: numba's defaults apply")
        return False
    try:
        impl = _impl_class()
        classes = getattr(impl, "_locator_classes", None)
        cache_cls = getattr(_caching, "Cache", None)
        if not isinstance(classes, list) or not isinstance(cache_cls, type) \
                or not callable(getattr(cache_cls, "__init__", None)):
            _warn_once("layout", "numba.core.caching is not laid out as expected (CacheImpl."
                       "_locator_classes, Cache): numba's defaults apply")
            return False
        if FlexjointCacheLocator not in classes:
            classes.insert(0, FlexjointCacheLocator)
        _wrap_cache_init(cache_cls)
    except Exception as exc:
        _warn_once("install", f"could not install ({exc!r}): numba's defaults apply")
        return False
    override = os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES", "")
    if override and "FlexjointCacheLocator" not in override:
        _warn_once("override", "NUMBA_CACHE_LOCATOR_CLASSES replaces numba's locator list, so "
                   "flexjoint's kernels get numba's default cache (own-file stamp, no save lock)")
        return False
    return True


ACTIVE = install()
