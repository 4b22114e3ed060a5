"""Lattice-cell hashing of the noise ops in numpy (for tests and constants).

The hash itself, ``lowbias32``, lives in :mod:`mi_bandlimit.hashing`.
"""

from __future__ import annotations

import numpy as np

from ..hashing import INV_2_24, M1, M2, lowbias32, lowbias32_np

__all__ = ["INV_2_24", "M1", "M2", "lowbias32", "lowbias32_np", "cell_seed_np", "unit_np"]


def cell_seed_np(ix: np.ndarray, iy: np.ndarray, period: int, salt: int) -> np.ndarray:
    """Seed of lattice cell (ix, iy): hash of (ix mod period) + period (iy mod period) + salt."""
    ixm = np.mod(np.asarray(ix, dtype=np.int64), period)
    iym = np.mod(np.asarray(iy, dtype=np.int64), period)
    return lowbias32_np(((ixm + period * iym + salt) & 0xFFFFFFFF).astype(np.uint32))


def unit_np(h: np.ndarray) -> np.ndarray:
    """A hash as a float in [0, 1): the top 24 bits over 2^24."""
    return (np.asarray(h, dtype=np.uint32) >> np.uint32(8)).astype(np.float64) * INV_2_24
