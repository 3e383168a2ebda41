"""numba's on-disk cache: never stale, and safe for read-only installs (imported first by ``field``).

**The cache policy (the one place it is written down).** numba keys a cached kernel on its own
source file only, but a kernel that calls a jitted function of another module has that callee's
compiled code linked in: after an edit to ``field/kernels.py`` a cached ``planner/_kernels.py``
kernel would keep running the old callee. Here every kernel of ``field``, ``scenes`` and
``planner`` is keyed on :data:`SOURCE_KEY` instead, a hash of *all* ``.py`` sources of the three
packages (computed once at import by hashing the file bytes, a few milliseconds): any edit to any
module (a kernel, a constant a kernel freezes, a tolerance) invalidates every cached kernel of
the packages, and they compile again on first use. This is done by cache locators that wrap
numba's own ones (same folders, ``__pycache__`` / ``NUMBA_CACHE_DIR`` / the home's cache) and add
the key to the source stamp numba stores in each index; a stale index is discarded by numba
itself, and its entries are overwritten in place (no stale files pile up). The price: after an
edit, the first run compiles again every kernel it uses (a cold start, as on a fresh clone).
With this policy cross-module calls between cached kernels are safe, which is what lets
``field``'s kernel modules and ``planner/_kernels.py`` share helpers instead of copying them.
``tests/field/test_numba_cache.py`` edits a callee in a copy of the packages and checks that the caller
sees the edit (it fails with numba's default per-module cache). A user's own
``NUMBA_CACHE_LOCATOR_CLASSES`` is left alone (and the guarantee with it).

The kernels of ``field``, ``scenes`` and ``planner`` are compiled with ``cache=True``. numba
picks the cache folder when a kernel is *decorated* (at import): ``NUMBA_CACHE_DIR``, else the
package's ``__pycache__``, else the user's cache folder (``~/.cache``). When none of them can be
written (a read-only install with no writable home, or a ``NUMBA_CACHE_DIR`` that is not a
folder), numba raises ``RuntimeError: cannot cache function ...: no locator available`` and the
import fails.

:func:`ensure_cache` runs numba's own locator test on the packages' folders once, before any
kernel is decorated. If no locator works it points numba at a fresh temporary folder
(``tempfile.mkdtemp``; compiled kernels then last for the process only), and if not even that
can be written it turns caching off (every process compiles again). Either way it logs a
warning saying so. ``FIELD_CACHE_FALLBACK`` records what was done: ``None`` (numba's own
choice works), ``"tempdir"`` or ``"disabled"``.
"""

from __future__ import annotations

import atexit
import hashlib
import logging
import os
import shutil
import tempfile
import time

log = logging.getLogger("field")

#: What :func:`ensure_cache` did: None, "tempdir" or "disabled".
FIELD_CACHE_FALLBACK = None

_PACKAGES = ("field", "scenes", "planner")
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_PACKAGE_DIRS = tuple(os.path.join(_ROOT, pkg) for pkg in _PACKAGES)


def source_key(root=_ROOT):
    """Hash (hex) of every ``.py`` file of ``field``, ``scenes`` and ``planner`` under ``root``:
    relative path and bytes, in sorted order."""
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        base = os.path.join(root, pkg)
        for folder, dirs, files in os.walk(base):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            for name in sorted(files):
                if name.endswith(".py"):
                    path = os.path.join(folder, name)
                    h.update(os.path.relpath(path, root).replace(os.sep, "/").encode())
                    h.update(b"\0")
                    with open(path, "rb") as f:
                        h.update(f.read())
                    h.update(b"\0")
    return h.hexdigest()


#: The key every cached kernel of the packages is stamped with (see the module docstring).
SOURCE_KEY = source_key()


def _ours(py_file):
    path = os.path.abspath(py_file)
    return any(path.startswith(d + os.sep) for d in _PACKAGE_DIRS)


def _keyed_locator(base):
    """``base`` (one of numba's source-file locators) restricted to the packages' files, its
    source stamp extended by :data:`SOURCE_KEY`."""

    class Keyed(base):
        def get_source_stamp(self):
            return (super().get_source_stamp(), SOURCE_KEY)

        @classmethod
        def from_function(cls, py_func, py_file):
            if not _ours(py_file):
                return None
            return super().from_function(py_func, py_file)

    Keyed.__name__ = Keyed.__qualname__ = "FisherKeyed" + base.__name__.lstrip("_")
    return Keyed


def install_keyed_locators():
    """Put the keyed locators in front of numba's own (idempotent); False when numba's
    caching internals are not as expected (then numba's default policy applies)."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    if impl is None:  # pragma: no cover - other numba versions
        log.warning("numba's cache implementation not found; cached kernels are keyed per module only")
        return False
    classes = list(impl._locator_classes)
    if any(getattr(c, "_fisher_keyed", False) for c in classes):
        return True
    names = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")
    bases = [getattr(caching, n, None) or getattr(caching, "_" + n, None) for n in names]
    if any(b is None for b in bases):  # pragma: no cover - other numba versions
        log.warning("numba's cache locators not found; cached kernels are keyed per module only")
        return False
    keyed = []
    for b in bases:
        k = _keyed_locator(b)
        k._fisher_keyed = True
        keyed.append(k)
    impl._locator_classes = keyed + classes
    return True


def _package_files():
    out = []
    for pkg in _PACKAGES:
        path = os.path.join(_ROOT, pkg, "__init__.py")
        if os.path.isfile(path):
            out.append(path)
    return out


def _locator_works(source_file):
    """Whether numba finds a writable cache folder for kernels defined in ``source_file``:
    decorating a function with ``cache=True`` runs numba's locator search (nothing compiles)."""
    import numba

    namespace = {}
    exec(compile("def _fisher_cache_probe():\n    return 0\n", source_file, "exec"), namespace)
    try:
        numba.njit(cache=True)(namespace["_fisher_cache_probe"])
    except RuntimeError:
        return False
    return True


def ensure_cache():
    """Make numba's ``cache=True`` work here, falling back as described above (idempotent)."""
    global FIELD_CACHE_FALLBACK
    if FIELD_CACHE_FALLBACK is not None:
        return FIELD_CACHE_FALLBACK
    try:
        import numba.core.config as config
    except ImportError:  # pragma: no cover - numba is a dependency
        return None
    if getattr(config, "CACHE_LOCATOR_CLASSES", ""):
        return None  # the user chose the locators: leave them alone
    files = _package_files()
    if all(_locator_works(f) for f in files):
        return None
    try:
        folder = tempfile.mkdtemp(prefix="fisher-numba-cache-")
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError:
        folder = None
    if folder is not None:
        atexit.register(shutil.rmtree, folder, True)
        config.CACHE_DIR = folder
        os.environ["NUMBA_CACHE_DIR"] = folder  # numba re-reads its configuration from the environment
        if all(_locator_works(f) for f in files):
            FIELD_CACHE_FALLBACK = "tempdir"
            log.warning("numba's cache folder is not writable (package folder, NUMBA_CACHE_DIR, home); "
                        "compiled kernels are cached in %s for this process only", folder)  # fmt: skip
            return FIELD_CACHE_FALLBACK
    from numba.core import dispatcher

    dispatcher.Dispatcher.enable_caching = lambda self: None  # kernels keep numba's NullCache
    FIELD_CACHE_FALLBACK = "disabled"
    log.warning("numba's cache is disabled: no writable cache folder (package folder, NUMBA_CACHE_DIR, home, "
                "temporary folder); every process compiles the kernels again")  # fmt: skip
    return FIELD_CACHE_FALLBACK


#: Seconds a process waits for another process that compiles the same kernel signature before it
#: compiles on its own (see :func:`install_compile_lock`).
COMPILE_LOCK_WAIT_S = 900.0


def _lock_path(cache, sig):
    folder = getattr(cache, "_cache_path", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_name", None)
    if not folder or not index:
        return None
    digest = hashlib.sha256(repr(sig).encode()).hexdigest()[:16]
    return os.path.join(folder, f"{index}.{digest}.lock")


def install_compile_lock():
    """One compile per kernel signature across processes (idempotent; POSIX only).

    Two processes that need the same uncached kernel (the test suite's workers, Dask workers, two
    runs started together) would each compile it. With this, the compile of one of the packages'
    cached kernels for a signature takes an exclusive ``flock`` on a lock file in the kernel's
    cache folder: a second process waits for it (at most :data:`COMPILE_LOCK_WAIT_S`), then
    finds the kernel in numba's cache and loads it instead of compiling. A lock is released when
    its compile ends, also by an exception, and by the kernel when a process dies. Nested compiles
    (a kernel's callees) take their own locks, in call order, so the call graph orders them and
    two processes cannot wait on each other; within a process the file locks are taken under
    numba's own compiler lock, so two threads cannot either. Nothing changes when caching is off.
    The environment variable ``FISHER_NUMBA_COMPILE_LOCK=0`` turns it off (each process compiles on its own).
    """
    if os.environ.get("FISHER_NUMBA_COMPILE_LOCK", "1") == "0":
        return False
    try:
        import fcntl  # noqa: F401 - POSIX only

        from numba.core import dispatcher, sigutils
        from numba.core.compiler_lock import global_compiler_lock

        from .atomic import flock_exclusive
    except ImportError:  # pragma: no cover - not POSIX, or another numba
        return False
    cls = dispatcher.Dispatcher
    if getattr(cls.compile, "_fisher_locked", False):
        return True
    original = cls.compile
    held = set()

    def compile(self, sig):
        cache = getattr(self, "_cache", None)
        py_func = getattr(self, "py_func", None)
        if cache is None or py_func is None or not _ours(py_func.__code__.co_filename):
            return original(self, sig)
        try:
            args, _ = sigutils.normalize_signature(sig)
            if self.overloads.get(tuple(args)) is not None:
                return original(self, sig)
        except Exception:  # an unusual signature: numba reports it
            return original(self, sig)
        path = _lock_path(cache, sig)
        if path is None or path in held:
            return original(self, sig)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            return original(self, sig)
        # numba's own (re-entrant, in-process) compiler lock first: no other thread of this
        # process compiles while this one holds or waits for a file lock
        with global_compiler_lock:
            try:
                try:
                    if not flock_exclusive(fd, COMPILE_LOCK_WAIT_S):
                        log.warning("waited %.0f s for another process compiling %s; compiling here",
                                    COMPILE_LOCK_WAIT_S, py_func.__qualname__)  # fmt: skip
                except OSError:  # a file system without flock: compile unlocked
                    pass
                held.add(path)
                try:
                    return original(self, sig)
                finally:
                    held.discard(path)
            finally:
                os.close(fd)  # releases the flock

    compile._fisher_locked = True
    cls.compile = compile
    return True


#: Logger of the one-line notice before the first compile of a process that misses the cache
#: (:func:`install_compile_notice`); INFO level, shown by the command line.
COMPILE_NOTICE_LOGGER = "field.compile"
#: Seconds the notice announces when no cold start was recorded in the cache folder yet: the
#: compile share of a first ``python -m planner run room`` (``benchmarks/cold_start.py``,
#: ``benchmarks/results/cold_start.json``: cold minus warm CPU time, 15.9 s; 30.0 before the
#: fused edge costs compiled one metric path only). A first ``optimize`` compiles about twice as much.
COLD_COMPILE_DEFAULT_S = 16.0
#: A process whose compiles took at least this long (s) records their time in the cache folder
#: (:data:`COLD_COMPILE_RECORD`), the estimate of the next notice.
COLD_COMPILE_RECORD_MIN_S = 1.0
COLD_COMPILE_RECORD = "fisher-cold-compile-seconds"

_NOTICE = {"shown": False, "depth": 0, "seconds": 0.0, "folder": None}


def _cache_misses(dispatcher, sig):
    """Whether numba will compile ``sig`` instead of loading it from the cache: the signature's
    key is not in the kernel's cache index (one small index read; numba reads the same file).
    False when it cannot tell (no cache, another numba)."""
    cache = getattr(dispatcher, "_cache", None)
    try:
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key not in cache._cache_file._load_index()
    except Exception:
        return False


def cold_compile_estimate(folder):
    """Seconds of the last recorded cold start in the cache ``folder`` (see
    :func:`install_compile_notice`), else :data:`COLD_COMPILE_DEFAULT_S`."""
    try:
        with open(os.path.join(folder, COLD_COMPILE_RECORD), encoding="ascii") as f:
            v = float(f.read(32))
        if 0.0 < v < 1e5:
            return v
    except (OSError, TypeError, ValueError):
        pass
    return COLD_COMPILE_DEFAULT_S


def _record_cold_compile():
    seconds, folder = _NOTICE["seconds"], _NOTICE["folder"]
    if seconds < COLD_COMPILE_RECORD_MIN_S or not folder:
        return
    path = os.path.join(folder, COLD_COMPILE_RECORD)
    tmp = f"{path}.{os.getpid()}.tmp"
    try:
        with open(tmp, "w", encoding="ascii") as f:
            f.write(f"{seconds:.1f}\n")
        os.replace(tmp, path)
    except OSError:
        try:
            os.remove(tmp)
        except OSError:
            pass


def install_compile_notice():
    """Log one line (logger :data:`COMPILE_NOTICE_LOGGER`, INFO) before the first compile of a
    process that misses numba's cache: "compiling the field kernels once (about N s); later runs
    start in about 1 s" (idempotent).

    A cache miss is seen before numba compiles (:func:`_cache_misses`); a warm process (every
    kernel loaded from the cache) logs nothing. ``N`` is the compile time of the last cold
    process of this cache folder (recorded at exit in :data:`COLD_COMPILE_RECORD`), else
    :data:`COLD_COMPILE_DEFAULT_S`. Nothing changes when caching is off.
    """
    try:
        from numba.core import dispatcher, sigutils
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    cls = dispatcher.Dispatcher
    if getattr(cls.compile, "_fisher_notice", False):
        return True
    inner = cls.compile

    def compile(self, sig):
        py_func = getattr(self, "py_func", None)
        if _NOTICE["depth"] or py_func is None or not _ours(py_func.__code__.co_filename):
            return inner(self, sig)
        try:
            args, _ = sigutils.normalize_signature(sig)
            loaded = self.overloads.get(tuple(args)) is not None
        except Exception:
            loaded = True
        if loaded or not _cache_misses(self, sig):
            return inner(self, sig)
        folder = getattr(self._cache, "_cache_path", None)
        if not _NOTICE["shown"]:
            _NOTICE["shown"], _NOTICE["folder"] = True, folder
            atexit.register(_record_cold_compile)
            logging.getLogger(COMPILE_NOTICE_LOGGER).info(
                "compiling the field kernels once (about %.0f s); later runs start in about 1 s",
                cold_compile_estimate(folder) if folder else COLD_COMPILE_DEFAULT_S)  # fmt: skip
        t0 = time.perf_counter()
        _NOTICE["depth"] += 1
        try:
            return inner(self, sig)
        finally:
            _NOTICE["depth"] -= 1
            _NOTICE["seconds"] += time.perf_counter() - t0

    compile._fisher_notice = True
    cls.compile = compile
    return True


install_keyed_locators()
ensure_cache()
install_compile_lock()
install_compile_notice()
