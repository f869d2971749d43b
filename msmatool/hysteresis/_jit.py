"""The compiled kernels' decorator: numba's ``njit(cache=True)`` wherever numba can keep a cache.

Where a kernel's cache goes: where ``NUMBA_CACHE_DIR`` says, if it is set; else, for an
installed msmatool (a ``site-packages`` folder), the user's cache folder
(``$XDG_CACHE_HOME/numba``, by default ``~/.cache/numba``: :class:`InstalledPackageLocator`);
else, for a source checkout or an editable install, next to the source (``__pycache__``), as
numba does by default (and, for an installed msmatool whose user cache folder cannot be
written, numba's own next choice, ``__pycache__``). So after ``pip install .`` the first run
compiles the kernels it uses and every later run loads them. An installed package's own folder
is avoided because pip
removes only the files it installed: cache files there would outlive ``pip uninstall``, and
the folder left behind would be imported, empty, in place of a later editable install of the
same checkout. Where no folder is writable (a read-only install run by an account without a
home, as in some containers), numba refuses ``cache=True`` with a RuntimeError at import;
:func:`kernel` then points numba's cache at a per-user folder of the temporary directory (and
``NUMBA_CACHE_DIR`` with it, for the processes this one starts), and compiles without a cache
only if even that is refused.

In msmatool's own process (the console script), a cached kernel is loaded without numba's
compiler set-up, and numba imports two optional integrations no kernel uses without what they
probe for; see :func:`_load_cached_kernels_without_compiler_set_up` and
:func:`_without_unused_integrations`.
"""

from __future__ import annotations

import os
import tempfile

from msmatool import _own_process

#: modules numba imports only to offer what no msmatool kernel uses, by the numba module that
#: imports them (when the first kernel is compiled, or loaded with what it uses from them)
_UNUSED_BY_KERNELS = {
    # to choose BLAS for the inner products of np.correlate/np.convolve inside kernels
    "numba.np.arraymath": "scipy.linalg.cython_blas",
    # to type cffi functions passed to kernels
    "numba.core.typing.cffi_utils": "cffi",
}


def _without_unused_integrations() -> None:
    """Have numba's array-math and cffi typing modules (and its settings) import without what
    they probe for.

    ``numba.np.arraymath`` imports ``scipy.linalg`` (0.1-0.2 s, most of it scipy's array-API
    layer) and ``numba.core.typing.cffi_utils`` builds a ``cffi.FFI`` (0.05-0.1 s: cffi's C
    parser compiles its lexer's expressions); a compile imports both, and loading a cached
    kernel that uses an array function imports the first. Refused to them while they import
    (:func:`msmatool._own_process.while_first_importing`: in the importing thread only), both
    count as absent: numba's inner products are plain loops, and a cffi function cannot be a
    kernel's argument. Nothing else changes: a kernel that calls ``np.dot`` imports
    ``scipy.linalg`` itself when it compiles, and ``import cffi`` works as ever. Only the
    console script does this; a program that imports msmatool keeps numba as it is.
    """
    for module, probed in _UNUSED_BY_KERNELS.items():
        _own_process.while_first_importing(module, refused=lambda probed=probed: (probed,))
    # numba's settings read PyYAML only for a .numba_config.yaml in the working folder (and
    # Dask installs PyYAML: 20-30 ms to import); without that file it is not asked for
    _own_process.while_first_importing("numba.core.config", refused=lambda: () if (
        os.path.isfile(".numba_config.yaml")) else ("yaml",))


if _own_process.console:  # before numba imports
    _without_unused_integrations()

import numba  # noqa: E402
from numba import njit  # noqa: E402
from numba.core import caching  # noqa: E402


def _load_cached_kernels_without_compiler_set_up() -> None:
    """Load a cached kernel as numba does, but without the compiler's set-up first.

    numba's cache refreshes the target context before every load "to ensure it is
    initialized": on the first kernel of a process that imports and registers the typing and
    lowering tables of everything numba can compile (array methods, random generators, typed
    containers, unicode, jitclass; 0.2-0.3 s of a fresh ``msmatool identify`` of an
    8,000-sample log). A cached kernel needs none of them: its machine code is rebuilt from
    the cache file, the modules its environment names are imported by numba's unpickling, and
    it links against numba's runtime (NRT), which is initialized here as the refresh would. On
    a cache miss numba compiles next, and its compiler refreshes the context itself before
    typing anything. Only the console script does this.
    """
    from numba.core.runtime import nrt

    def load_overload(self, sig, target_context):
        nrt.rtsys.initialize(target_context)
        loaded = None  # stays None if numba's guard swallows a spurious I/O error
        with self._guard_against_spurious_io_errors():
            loaded = self._load_overload(sig, target_context)
        return loaded

    caching.Cache.load_overload = load_overload


if _own_process.console:
    _load_cached_kernels_without_compiler_set_up()


# numba 0.59-0.61 name these with a leading underscore
_USER_WIDE = getattr(caching, "UserWideCacheLocator", None) or caching._UserWideCacheLocator
_USER_PROVIDED = (getattr(caching, "UserProvidedCacheLocator", None)
                  or caching._UserProvidedCacheLocator)
_CACHE_IMPL = getattr(caching, "CacheImpl", None) or caching._CacheImpl


def installed_in_site_packages(path: str) -> bool:
    """Whether a source file belongs to an installed package (below a ``site-packages`` or
    ``dist-packages`` folder), not to a source checkout or an editable install."""
    return any(part in ("site-packages", "dist-packages")
               for part in os.path.normpath(os.path.abspath(path)).split(os.sep))


class InstalledPackageLocator(_USER_WIDE):
    """numba's user-wide cache locator, for msmatool's own kernels when msmatool is installed
    (see the module's docstring); it declines every other function, so numba finds the
    usual locator for them."""

    @classmethod
    def from_function(cls, py_func, py_file):
        if not (py_func.__module__ or "").startswith("msmatool.") or not (
                installed_in_site_packages(py_file)):
            return None
        return super().from_function(py_func, py_file)


def _register_locator() -> None:
    # after NUMBA_CACHE_DIR's locator, which keeps precedence, and before the in-tree one
    locators = _CACHE_IMPL._locator_classes
    if InstalledPackageLocator not in locators:
        locators.insert(locators.index(_USER_PROVIDED) + 1, InstalledPackageLocator)


_register_locator()


def _temporary_cache_dir() -> str:
    if hasattr(os, "getuid"):
        user = str(os.getuid())
    else:  # Windows
        import getpass

        try:
            user = getpass.getuser()
        except Exception:  # noqa: BLE001 - no user name to be had: one shared folder
            user = "user"
    return os.path.join(tempfile.gettempdir(), f"msmatool-numba-cache-{user}")


def kernel(**options):
    """``numba.njit(cache=True, **options)``, with the fallbacks of the module docstring."""
    def decorate(function):
        try:
            return njit(cache=True, **options)(function)
        except RuntimeError as exc:
            if "no locator available" not in str(exc):
                raise
        if not numba.config.CACHE_DIR:
            folder = _temporary_cache_dir()
            numba.config.CACHE_DIR = folder
            os.environ.setdefault("NUMBA_CACHE_DIR", folder)
            try:
                return njit(cache=True, **options)(function)
            except RuntimeError as exc:
                if "no locator available" not in str(exc):
                    raise
        return njit(**options)(function)
    return decorate


def readonly(values):
    """A read-only, C-contiguous float64 view of ``values`` (a copy only where a cast or a
    gather is needed), for a kernel's inputs.

    numba compiles a kernel once per argument type, and an array's read-only flag is part of
    its type: a model's arrays are read-only, a computed signal is not. A kernel whose inputs
    all pass through here compiles once where it compiled twice or three times (0.3-4 s each
    on a first run)."""
    import numpy as np

    view = np.ascontiguousarray(values, dtype=np.float64).view()
    view.flags.writeable = False
    return view
