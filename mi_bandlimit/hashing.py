"""Integer hashing shared by the noise ops and the Monte Carlo rule, in Dr.Jit and numpy.

``lowbias32`` (C. Wellons, "Hash Prospector", 2018): a 32-bit integer hash with
low bias, five operations per round. The noise ops seed one hash per lattice
cell and draw each impulse's random numbers by re-hashing the running state;
the ``mc`` rule hashes the input means' bits into per-lane normals.
"""

from __future__ import annotations

import numpy as np

M1 = 0x7FEB352D
M2 = 0x846CA68B
INV_2_24 = 1.0 / 16777216.0


def lowbias32(x):
    """lowbias32 on a Dr.Jit UInt32 array: x ^= x>>16; x *= M1; x ^= x>>15; x *= M2; x ^= x>>16."""
    x = x ^ (x >> 16)
    x = x * M1
    x = x ^ (x >> 15)
    x = x * M2
    return x ^ (x >> 16)


def lowbias32_np(x: np.ndarray) -> np.ndarray:
    """numpy version of :func:`lowbias32` on uint32 arrays (wrapping arithmetic)."""
    x = np.asarray(x, dtype=np.uint32)
    with np.errstate(over="ignore"):
        x = x ^ (x >> np.uint32(16))
        x = (x * np.uint32(M1)).astype(np.uint32)
        x = x ^ (x >> np.uint32(15))
        x = (x * np.uint32(M2)).astype(np.uint32)
        x = x ^ (x >> np.uint32(16))
    return x.astype(np.uint32)
