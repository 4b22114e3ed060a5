"""Tuner: genetic search for per-node smoothing rules on a (render time, error) Pareto frontier.

Yang & Barnes 2018, section 7 (PAPER.md "Tuner"). Not part of the ``mi_bandlimit`` package:
the package never imports it. Modules:

* :mod:`tuning.search` -- the genetic search (owns search only; the fitness is injected);
* :mod:`tuning.fitness` -- render-based fitness: RMS error vs a cached ground truth, and
  time relative to the plain shader measured interleaved;
* :mod:`tuning.checkpoint` -- the JSON checkpoint written after every generation;
* :mod:`tuning.run` -- tune / transfer / compare drivers and the output folder;
* :mod:`tuning.charts` -- matplotlib charts and image grids;
* :mod:`tuning.cli` -- ``python -m tuning tune | transfer | compare | report``.
"""

from .search import GeneticSearch, SearchConfig, SearchSpace

__all__ = ["GeneticSearch", "SearchConfig", "SearchSpace"]
