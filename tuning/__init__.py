"""The tuner: genetic search for per-node smoothing rules on a (render time, error) Pareto frontier.

Yang & Barnes 2018, section 7 (the tuner; docs/protocol.md). Installed as
``mi_bandlimit.tuning`` (from a checkout, the top-level folder ``tuning/``); the
``mi_bandlimit`` package itself never imports it. Modules:

* :mod:`.space` -- the search space: one gene (rule, rho, samples) per approximable node;
* :mod:`.search` -- the genetic search (owns search only; the fitness is injected);
* :mod:`.fitness` -- render-based fitness: RMS error vs a cached ground truth, and time
  relative to the plain shader measured interleaved on frozen renders;
* :mod:`.checkpoint` -- the JSON checkpoint written after every generation;
* :mod:`.run` -- tune / transfer / compare drivers, re-timing of the frontier, the output folder;
* :mod:`.cli` -- ``python -m mi_bandlimit.tuning tune | transfer | compare | report | ...``
  (console script ``mi-bandlimit-tune``);
* :mod:`.bench` -- wall time of a short and a full tuning of one configuration;
* :mod:`.paths` -- default folders (results/, docs/) and the command name documents print;
* :mod:`.experiments` -- the experiments built on the tuner (grid, report, stability,
  flicker): a subpackage of its own.

Figures (charts, image grids) come from :mod:`mi_bandlimit.figures`.
"""

from .search import GeneticSearch, SearchConfig
from .space import SearchSpace

__all__ = ["GeneticSearch", "SearchConfig", "SearchSpace"]
