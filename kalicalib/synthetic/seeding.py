"""Seeded random streams: every random choice of the engine is a pure function of its ids.

A stream is named (``"pose"``, ``"scene"``, ``"photo"``, ...) so that switching an appearance
group off does not shift the random numbers of the others.
"""

from __future__ import annotations

import zlib

import numpy as np


def stream_rng(seed: int, stream: str, *ids: int) -> np.random.Generator:
    """A generator seeded from ``(seed, stream, *ids)``; same arguments → same numbers."""
    key = [int(seed) & 0xFFFFFFFF, zlib.crc32(stream.encode())] + [int(i) & 0xFFFFFFFF for i in ids]
    return np.random.default_rng(np.random.SeedSequence(key))
