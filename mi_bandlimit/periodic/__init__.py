"""Periodic sub-programs smoothed as one function of one phase (Yang & Barnes 2018, supplement
sec. on periodic functions, generalised): detection (:mod:`.regions`) and the exact smoothed
moments (:mod:`.series`)."""

from .regions import Region, find_regions

__all__ = ["Region", "find_regions"]
