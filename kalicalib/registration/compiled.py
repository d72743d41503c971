"""Numba compilation of the registration's small hot loops, cached on disk.

The climbs of the likelihood (:mod:`.climb`) and the line fits (:mod:`.linefit`) evaluate a
few hundred residuals a few thousand times a frame: in numpy each evaluation is dozens of
calls on small arrays, and their overhead is the cost. Their kernels are compiled once per
install (about 2 s the first time) and loaded from numba's cache after (a third of a second
a process); where no cache folder is writable they are compiled in each process. Numba is
imported at a kernel's first call, so that commands which register nothing never load it.
"""

from __future__ import annotations

import functools
import threading

from ..errors import optional_import

_LOCK = threading.Lock()


def njit(**options):
    """numba's ``njit`` (numba imported here, on first use)."""
    return optional_import("numba", "numba").njit(**options)


class _Kernel:
    """A function compiled at its first call; the kernels of its module it calls are
    compiled first and put in the module's namespace, where numba's typing finds them."""

    def __init__(self, fn):
        functools.update_wrapper(self, fn)
        self.py_func, self._dispatcher = fn, None

    def dispatcher(self):
        with _LOCK:
            return self._resolved()

    def _resolved(self):
        if self._dispatcher is None:
            namespace = self.py_func.__globals__
            for name in self.py_func.__code__.co_names:
                if isinstance(namespace.get(name), _Kernel):
                    namespace[name] = namespace[name]._resolved()
            self._dispatcher = self._compile()
        return self._dispatcher

    def _compile(self):
        try:
            return njit(cache=True, nogil=True)(self.py_func)
        except RuntimeError:  # numba: no cache locator available for the file
            return njit(nogil=True)(self.py_func)

    def __call__(self, *args):
        dispatcher = self._dispatcher  # compiled: no lock to take
        return (dispatcher or self.dispatcher())(*args)


def compiled(fn):
    """``fn`` compiled by numba at its first call (no fast-math: IEEE arithmetic in the order
    written), releasing the GIL, cached on disk where numba finds a writable folder."""
    return _Kernel(fn)
