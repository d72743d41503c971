"""Numba compilation of the registration's small hot loops, cached on disk.

The climbs of the likelihood (:mod:`.climb`) and the line fits (:mod:`.linefit`) evaluate a
few hundred residuals a few thousand times a frame: in numpy each evaluation is dozens of
calls on small arrays, and their overhead is the cost. Their kernels are compiled once per
install (about 2 s the first time) and loaded from numba's cache after (a third of a second
a process); where no cache folder is writable they are compiled in each process.
"""

from __future__ import annotations

from numba import njit


def compiled(fn):
    """``fn`` compiled by numba (no fast-math: IEEE arithmetic in the order written), releasing
    the GIL, cached on disk where numba finds a writable folder."""
    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # numba: no cache locator available for the file
        return njit(nogil=True)(fn)
