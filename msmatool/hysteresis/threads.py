"""One BLAS thread while an identification runs, and the number of cores for the searches.

The identification's linear algebra is on matrices of a few dozen columns (Gram matrices, the
Levenberg–Marquardt steps, BVLS), where OpenBLAS's threads cost more than they give: an
eigendecomposition of a 27 x 27 matrix took 4.5 ms with two threads on a loaded two-core
machine against 0.06 ms with one, and that made the larger orders of ``--orders auto`` five
times slower. The searches put their candidates on the cores themselves instead
(:func:`search_workers`). The results do not depend on it: OpenBLAS gives these products the
same bits with one thread or two (checked on the shared piezo, demo and benchmark logs).

:func:`single_blas_thread` sets every OpenBLAS library loaded in the process to one thread
while the outermost call is inside it, and restores the previous counts after (the way
threadpoolctl does it, through each library's own ``openblas_set_num_threads``). Where the
loaded libraries cannot be listed (no ``/proc/self/maps``) or are not OpenBLAS, it does
nothing.
"""

from __future__ import annotations

import ctypes
import os
import threading
from contextlib import contextmanager

#: (get, set) symbol pairs of the OpenBLAS builds numpy and scipy ship (the scipy-openblas
#: wheels prefix the names, the ILP64 one suffixes them)
_SYMBOLS = (
    ("openblas_get_num_threads", "openblas_set_num_threads"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
)

_lock = threading.Lock()
_depth = 0
_saved = []
_controls = {}  # library path -> (get, set) or None


def _loaded_openblas():
    """(get, set) of every OpenBLAS library loaded now."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            paths = {line.split(None, 5)[-1].strip() for line in maps
                     if "openblas" in line.lower() and ".so" in line}
    except OSError:
        return []
    found = []
    for path in sorted(paths):
        if path not in _controls:
            control = None
            try:
                library = ctypes.CDLL(path)
            except OSError:
                library = None
            for get_name, set_name in _SYMBOLS if library is not None else ():
                get, set_ = getattr(library, get_name, None), getattr(library, set_name, None)
                if get is not None and set_ is not None:
                    get.restype, get.argtypes = ctypes.c_int, []
                    set_.restype, set_.argtypes = None, [ctypes.c_int]
                    control = (get, set_)
                    break
            _controls[path] = control
        if _controls[path] is not None:
            found.append(_controls[path])
    return found


@contextmanager
def single_blas_thread():
    """Run the block with one OpenBLAS thread (nested and concurrent uses share one setting:
    the counts are restored when the last one leaves)."""
    global _depth, _saved
    with _lock:
        if _depth == 0:
            _saved = [(set_, get()) for get, set_ in _loaded_openblas()]
            for set_, _ in _saved:
                set_(1)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                for set_, count in _saved:
                    set_(count)
                _saved = []


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity, where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def search_workers(tasks: int) -> int:
    """Threads for ``tasks`` independent candidates of a search: the cores this process may
    run on, at most one per task."""
    return max(1, min(available_cores(), tasks))
