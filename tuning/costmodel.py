"""A per-scene cost model: a program's render time predicted from its kernel op count.

Interleaved timing is most of what one candidate costs the tuner once its kernel is compiled
(at 480x320 on 2 cores: ~0.6 s of timing against ~1 s of compiling), and most candidates of a
genetic search are far from the frontier. The render fitness therefore times a candidate for
real only where it could matter; the rest get the model's time:

* :class:`CostModel` -- ``time ~= a + b * ops_ratio`` (``ops_ratio`` = the candidate's kernel
  operation count / the plain render's, as :mod:`.fitness` records it; ``time`` = the measured
  relative render time), a least-squares line through the candidates timed so far on this scene.
  ``a`` is what every render pays (ray tracing, film), ``b`` the cost of one op relative to the
  plain kernel. ``spread`` is the robust standard deviation of ``log(measured / predicted)``
  (1.4826 x the median absolute residual): it is mostly the timing noise of the measured points
  (on a loaded 2-core machine, programs of equal op count measure 1.1x to 2.8x with 3 pairs);
* :class:`TimingPolicy` -- what the search hands the fitness with each candidate: the model and
  the current frontier. :meth:`TimingPolicy.predicted_time` returns ``None`` ("time it") when the
  model is unsure (too few points, a slope that is not positive, a spread over
  :data:`MAX_SPREAD`, an op count outside the calibrated range by more than
  :data:`EXTRAPOLATE`) or when the candidate, at an optimistic time ``predicted * exp(-margin)``
  with ``margin = max(MIN_MARGIN, 2 * spread)``, is not dominated by the frontier; otherwise the
  predicted time, recorded with ``time_source = "model"``.

A model-timed candidate is dominated, at a time below its own, by a really timed frontier point,
so it never reaches the frontier: every frontier point has a measured time and is re-timed after
the search (:func:`.run.retime_frontier`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

MIN_POINTS = 6        # timed candidates before the model is trusted
MAX_SPREAD = 0.5      # robust std of the log residuals above which the model is not trusted
MIN_MARGIN = 0.15     # a candidate within ~15% (or 2 spreads) of the frontier is timed
EXTRAPOLATE = 1.25    # op ratios this far outside the calibrated range are timed


@dataclass(frozen=True)
class CostModel:
    """``time = intercept + slope * ops_ratio``, fitted on ``n`` timed candidates whose op
    ratios span ``[lo, hi]``; ``spread``: robust std (MAD) of ``log(measured / predicted)``."""

    intercept: float
    slope: float
    spread: float
    n: int
    lo: float
    hi: float

    @classmethod
    def fit(cls, points: Iterable[Sequence[float]]) -> "CostModel | None":
        """Least-squares line through ``(ops_ratio, time)`` points; None with fewer than two
        distinct op ratios (nothing to fit)."""
        P = np.array([p for p in points if all(math.isfinite(float(x)) for x in p)], dtype=float)
        if P.ndim != 2 or len(P) < 2 or np.ptp(P[:, 0]) <= 0:
            return None
        x, t = P[:, 0], P[:, 1]
        slope, intercept = np.polyfit(x, t, 1)
        pred = intercept + slope * x
        if np.any(pred <= 0):
            spread = math.inf
        else:
            spread = float(1.4826 * np.median(np.abs(np.log(t / pred))))
        return cls(float(intercept), float(slope), spread, len(P), float(x.min()), float(x.max()))

    def predict(self, ops_ratio: float) -> float:
        return self.intercept + self.slope * float(ops_ratio)

    def sure(self, ops_ratio: float) -> bool:
        """Whether the prediction at ``ops_ratio`` is trusted (see the module docstring)."""
        return (self.n >= MIN_POINTS and self.slope > 0 and self.spread <= MAX_SPREAD
                and self.lo / EXTRAPOLATE <= ops_ratio <= self.hi * EXTRAPOLATE
                and self.predict(ops_ratio) > 0)

    @property
    def margin(self) -> float:
        return max(MIN_MARGIN, 2.0 * self.spread)


@dataclass(frozen=True)
class TimingPolicy:
    """The cost model and the frontier ``(time, error)`` points the fitness decides against.

    Picklable (plain numbers), so it travels with a candidate to a dask worker."""

    model: CostModel | None
    frontier: tuple[tuple[float, float], ...] = field(default_factory=tuple)

    @classmethod
    def from_records(cls, records: Iterable, frontier: Iterable[Sequence[float]]) -> "TimingPolicy":
        """Fit the model on the records timed for real (``info["time_source"] == "measured"``
        with an ``ops_ratio``); ``frontier``: the archive's non-dominated points."""
        pts = [(r.info["ops_ratio"], r.time) for r in records
               if r.status == "ok" and r.info.get("time_source") == "measured" and "ops_ratio" in r.info]
        return cls(CostModel.fit(pts), tuple((float(t), float(e)) for t, e in frontier))

    def predicted_time(self, ops_ratio: float, error: float) -> float | None:
        """The model's time for a candidate clearly off the frontier; None: time it for real."""
        m = self.model
        if m is None or not m.sure(ops_ratio):
            return None
        t = m.predict(ops_ratio)
        optimistic = t * math.exp(-m.margin)
        if any(ft <= optimistic and fe <= error for ft, fe in self.frontier):
            return t
        return None
