"""The compiled kernels' decorator: numba's ``njit(cache=True)`` wherever numba can keep a cache.

numba writes a kernel's cache next to its source (``__pycache__`` of the installed package)
when that is writable, else into the user's cache folder (``$XDG_CACHE_HOME/numba``, by default
``~/.cache/numba``), or where ``NUMBA_CACHE_DIR`` says; so after ``pip install .`` the first
run compiles the kernels it uses and every later run loads them. Where none of these is
writable (a read-only install run by an account without a home, as in some containers), numba
refuses ``cache=True`` with a RuntimeError at import; :func:`kernel` then points numba's cache
at a per-user folder of the temporary directory (and ``NUMBA_CACHE_DIR`` with it, for the
processes this one starts), and compiles without a cache only if even that is refused.
"""

from __future__ import annotations

import os
import tempfile

import numba
from numba import njit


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
