"""Integer hashing shared by the noise ops, in Dr.Jit and in numpy (for tests and constants).

``lowbias32`` (C. Wellons, "Hash Prospector", 2018): a 32-bit integer hash with
low bias, five operations per round. The noise ops seed one hash per lattice
cell and draw each impulse's random numbers by re-hashing the running state.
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


def cell_seed_np(ix: np.ndarray, iy: np.ndarray, period: int, salt: int) -> np.ndarray:
    """Seed of lattice cell (ix, iy): hash of (ix mod period) + period (iy mod period) + salt."""
    ixm = np.mod(np.asarray(ix, dtype=np.int64), period)
    iym = np.mod(np.asarray(iy, dtype=np.int64), period)
    return lowbias32_np(((ixm + period * iym + salt) & 0xFFFFFFFF).astype(np.uint32))


def unit_np(h: np.ndarray) -> np.ndarray:
    """A hash as a float in [0, 1): the top 24 bits over 2^24."""
    return (np.asarray(h, dtype=np.uint32) >> np.uint32(8)).astype(np.float64) * INV_2_24
