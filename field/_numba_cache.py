"""numba's on-disk cache, made safe for read-only installs (imported first by ``field``).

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
import logging
import os
import shutil
import tempfile

log = logging.getLogger("field")

#: What :func:`ensure_cache` did: None, "tempdir" or "disabled".
FIELD_CACHE_FALLBACK = None

_PACKAGES = ("field", "scenes", "planner")


def _package_files():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = []
    for pkg in _PACKAGES:
        path = os.path.join(root, pkg, "__init__.py")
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


ensure_cache()
