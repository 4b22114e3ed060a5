"""Genetic search over per-node rule choices, ranked on a (time, error) Pareto frontier.

This module owns the *search only* (Yang & Barnes 2018, section 7; docs/protocol.md, "The tuner");
what a candidate costs and how wrong it is comes from an injected ``fitness``: any
picklable callable ``fitness(choices) -> {"time": float, "error": float, ...}`` taking
the choice dict :func:`mi_bandlimit.smooth` accepts (see :meth:`SearchSpace.to_choices`).

Genome and search space: :mod:`.space` (one gene ``(rule, rho, samples)`` per approximable
node of the traced program).

Per generation (population ``P``):

* generation 0: one all-same individual per rule (none, gaussian, dorn, box, tent, mc at
  every sample count; a node lacking the rule falls back to one it allows), then two-point
  crossovers of random pairs of those until ``P``;
* later: ``25%`` elites by Pareto rank over *everything evaluated so far* (ties in the last
  front broken by crowding distance in log space), ``20%`` two-point crossover of two
  tournament winners (size 4), ``20%`` crossover of a winner with an initial individual,
  the rest mutation of a winner: 1, 2 or 4 consecutive genes redrawn, or one choice set on
  a whole subtree (the approximable nodes feeding a node, itself included).

No genome is evaluated twice (genes that cannot change the emitted program are canonicalised by
:meth:`.space.SearchSpace.canonical`, so equal programs are equal genomes). A fitness that
takes a timing policy (``fitness.takes_timing_policy``, as :class:`.fitness.RenderFitness`)
is called as ``fitness(choices, policy)`` with a :class:`.costmodel.TimingPolicy` fitted on
the candidates timed so far: it times for real only the candidates that could reach the
frontier and gives the others the cost model's time (``SearchConfig.cost_model``; inline, the
policy is refitted before every candidate, on an executor once per generation). A candidate whose fitness raises or returns a non-finite
objective is recorded as failed (rank last) and the search goes on. Each generation's
randomness comes from ``random.Random(f"{seed}:{generation}")``, so the same seed and the
same fitness values give the same genomes, and a resumed search continues exactly where
a finished generation left it (the checkpoint holds every record).
"""

from __future__ import annotations

import logging
import math
import random
import time as _time
from concurrent.futures import Executor, Future
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .costmodel import TimingPolicy
from .space import Genome, SearchSpace

log = logging.getLogger("tuning")


# ---------------------------------------------------------------------------------------
# genetic operators (pure functions of the rng)
# ---------------------------------------------------------------------------------------
def two_point_crossover(a: Genome, b: Genome, rng: random.Random) -> Genome:
    """``a[:i] + b[i:j] + a[j:]`` for random cut points ``0 <= i < j <= len``."""
    n = len(a)
    if n < 2:
        return b if rng.random() < 0.5 else a
    i, j = sorted(rng.sample(range(n + 1), 2))
    return a[:i] + b[i:j] + a[j:]


def mutate(genome: Genome, space: SearchSpace, rng: random.Random) -> Genome:
    """Redraw 1, 2 or 4 consecutive genes, or set one choice on a whole subtree (1 in 4)."""
    n = len(genome)
    g = list(genome)
    kind = rng.randrange(4)
    if kind < 3:
        width = min((1, 2, 4)[kind], n)
        start = rng.randrange(n - width + 1)
        for i in range(start, start + width):
            g[i] = space.random_gene(i, rng)
    else:
        root = rng.randrange(n)
        rule, rho, samples = space.random_gene(root, rng)
        for i in space.subtrees[root]:
            g[i] = space.canonical(i, rule, rho, samples)
    return tuple(g)


# ---------------------------------------------------------------------------------------
# ranking
# ---------------------------------------------------------------------------------------
def pareto_ranks(objectives: np.ndarray) -> np.ndarray:
    """Pareto rank (0 = non-dominated) of each row of an ``(n, 2)`` array (minimised).

    Rows with a non-finite objective (failed candidates) get rank ``n`` (last).
    We use pymoo's ``NonDominatedSorting`` rather than our own loop: it is a maintained,
    tested implementation (Deb et al.'s fast sort and faster variants) that treats equal
    points correctly (neither dominates), and the archive grows to ~800 points in a full
    run where an O(n^2) Python sort would start to show. The rest of NSGA-II's machinery
    (pymoo's operators work on real/integer vectors, its survival on one population) does
    not fit a categorical genome ranked over an archive, so it is written here.
    """
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    F = np.asarray(objectives, dtype=float).reshape(-1, 2)
    ranks = np.full(len(F), len(F), dtype=int)
    ok = np.flatnonzero(np.isfinite(F).all(axis=1))
    if len(ok):
        fronts = NonDominatedSorting().do(F[ok])
        for r, front in enumerate(fronts):
            ranks[ok[front]] = r
    return ranks


def crowding(objectives: np.ndarray) -> np.ndarray:
    """Crowding distance (pymoo's) of points of one front, in log(time), log(error)."""
    from pymoo.operators.survival.rank_and_crowding.metrics import calc_crowding_distance

    F = np.log(np.maximum(np.asarray(objectives, dtype=float).reshape(-1, 2), 1e-12))
    if len(F) <= 2:
        return np.full(len(F), np.inf)
    return calc_crowding_distance(F)


def is_dominated(p: Sequence[float], others: Iterable[Sequence[float]]) -> bool:
    """True if some point of ``others`` is <= ``p`` in both objectives and < in one."""
    return any(o[0] <= p[0] and o[1] <= p[1] and (o[0] < p[0] or o[1] < p[1]) for o in others)


# ---------------------------------------------------------------------------------------
# records and configuration
# ---------------------------------------------------------------------------------------
@dataclass
class Record:
    """One evaluated genome."""

    genome: Genome
    generation: int
    time: float
    error: float
    status: str = "ok"                 # "ok" | "failed"
    info: dict = field(default_factory=dict)   # compile_s, ops, message, ...

    @property
    def objectives(self) -> tuple[float, float]:
        return (self.time, self.error) if self.status == "ok" else (math.inf, math.inf)

    def to_json(self) -> dict:
        d = asdict(self)
        d["genome"] = [list(g) for g in self.genome]
        for k in ("time", "error"):
            if not math.isfinite(d[k]):
                d[k] = None
        return d

    @classmethod
    def from_json(cls, d: dict, space: SearchSpace) -> "Record":
        def num(x):
            return math.inf if x is None else float(x)
        return cls(space.validate(d["genome"]), int(d["generation"]), num(d["time"]),
                   num(d["error"]), d.get("status", "ok"), dict(d.get("info", {})))


@dataclass
class SearchConfig:
    """Parameters of the genetic search (Yang & Barnes 2018, section 7; defaults are the full tuning)."""

    population: int = 40
    generations: int = 20
    seed: int = 0
    elitism: float = 0.25
    crossover: float = 0.20
    initial_crossover: float = 0.20
    tournament: int = 4
    minutes: float | None = None       # stop after the generation that passes this budget
    cost_model: bool = True            # time for real only candidates near the frontier

    def check(self) -> None:
        if self.population < 2:
            raise ValueError(f"population must be at least 2, got {self.population}")
        if self.generations < 1:
            raise ValueError(f"generations must be at least 1, got {self.generations}")
        if not (0 <= self.elitism < 1 and 0 <= self.crossover and 0 <= self.initial_crossover
                and self.elitism + self.crossover + self.initial_crossover <= 1):
            raise ValueError("elitism, crossover and initial_crossover must be fractions summing to <= 1")
        if self.tournament < 1:
            raise ValueError(f"tournament size must be >= 1, got {self.tournament}")
        if self.minutes is not None and self.minutes <= 0:
            raise ValueError(f"minutes must be positive, got {self.minutes}")

    def counts(self) -> tuple[int, int, int, int]:
        """(elites, crossovers, initial crossovers, mutations) per generation."""
        P = self.population
        e = max(1, round(self.elitism * P))
        c = round(self.crossover * P)
        ic = round(self.initial_crossover * P)
        return e, c, ic, max(0, P - e - c - ic)


class InlineExecutor(Executor):
    """A concurrent.futures Executor that runs each call at once, in this process.

    The default: render timings must not compete with each other for the 2 cores.
    """

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 -- delivered through the future
            if isinstance(e, (KeyboardInterrupt, SystemExit)):
                raise
            f.set_exception(e)
        return f


# ---------------------------------------------------------------------------------------
# the search
# ---------------------------------------------------------------------------------------
class GeneticSearch:
    """Runs the genetic search; state is ``records`` (the archive) and ``populations``.

    Args:
        space: the genome layout.
        fitness: picklable ``fitness(choices: dict) -> {"time", "error", ...}``.
        config: search parameters.
        executor: where candidates are evaluated (default :class:`InlineExecutor`).
        on_generation: called as ``on_generation(search)`` after every finished generation
            (the checkpoint writer).
        progress: show a tqdm bar.
    """

    def __init__(self, space: SearchSpace, fitness: Callable[[dict], dict],
                 config: SearchConfig | None = None, executor: Executor | None = None,
                 on_generation: Callable[["GeneticSearch"], None] | None = None,
                 progress: bool = False) -> None:
        self.space = space
        self.fitness = fitness
        self.config = config or SearchConfig()
        self.config.check()
        self.executor = executor or InlineExecutor()
        self.on_generation = on_generation
        self.progress = progress
        self.records: list[Record] = []
        self.populations: list[list[int]] = []      # record indices of each generation
        self.elapsed_s = 0.0
        self.stopped = ""                          # why the search stopped

    # state -------------------------------------------------------------------------------
    @property
    def generation(self) -> int:
        """Number of finished generations."""
        return len(self.populations)

    def state(self) -> dict:
        """JSON-ready search state (see :mod:`.checkpoint`)."""
        return {"records": [r.to_json() for r in self.records], "populations": self.populations,
                "elapsed_s": self.elapsed_s}

    def load_state(self, state: dict) -> None:
        self.records = [Record.from_json(d, self.space) for d in state["records"]]
        self.populations = [list(map(int, p)) for p in state["populations"]]
        self.elapsed_s = float(state.get("elapsed_s", 0.0))
        n = len(self.records)
        if any(not 0 <= i < n for p in self.populations for i in p):
            raise ValueError("checkpoint populations refer to records that are not there")
        # records past the last finished generation (a killed run) are dropped
        last = max((i for p in self.populations for i in p), default=-1)
        self.records = self.records[:last + 1]

    def ranks(self) -> np.ndarray:
        return pareto_ranks(np.array([r.objectives for r in self.records], dtype=float))

    def frontier(self) -> list[Record]:
        """Non-dominated successful records over everything evaluated, by time."""
        if not self.records:
            return []
        ranks = self.ranks()
        front = [r for r, k in zip(self.records, ranks) if k == 0 and r.status == "ok"]
        return sorted(front, key=lambda r: (r.time, r.error))

    def best_error(self, max_time: float = 2.0) -> float:
        errs = [r.error for r in self.records if r.status == "ok" and r.time <= max_time]
        return min(errs) if errs else math.inf

    # breeding ----------------------------------------------------------------------------
    def _rng(self, generation: int) -> random.Random:
        return random.Random(f"tuning:{self.config.seed}:{generation}")

    def _elites(self, ranks: np.ndarray, k: int) -> list[int]:
        ok = [i for i, r in enumerate(self.records) if r.status == "ok"]
        chosen: list[int] = []
        for rank in sorted({int(ranks[i]) for i in ok}):
            front = [i for i in ok if ranks[i] == rank]
            if len(chosen) + len(front) <= k:
                chosen += front
            else:
                cd = crowding(np.array([self.records[i].objectives for i in front]))
                order = sorted(range(len(front)), key=lambda j: (-cd[j], front[j]))
                chosen += [front[j] for j in order[:k - len(chosen)]]
            if len(chosen) >= k:
                break
        return chosen

    def _tournament(self, pool: list[int], ranks: np.ndarray, rng: random.Random) -> Genome:
        entrants = [rng.choice(pool) for _ in range(self.config.tournament)]
        best = min(entrants, key=lambda i: (ranks[i], self.records[i].error, i))
        return self.records[best].genome

    def breed(self, generation: int) -> tuple[list[int], list[Genome]]:
        """Elites (record indices) and the new genomes of ``generation``."""
        rng = self._rng(generation)
        space = self.space
        seen = {r.genome for r in self.records}
        new: list[Genome] = []

        def fresh(g: Genome) -> bool:
            if g in seen or not space.feasible(g):
                return False
            seen.add(g)
            new.append(g)
            return True

        def add(make: Callable[[], Genome], tries: int = 60) -> None:
            for _ in range(tries):
                if fresh(make()):
                    return
            # the operator keeps producing known genomes: fall back to a fresh mutation chain
            g = make()
            for _ in range(tries):
                g = mutate(g, space, rng)
                if fresh(g):
                    return

        initial = space.initial()
        if generation == 0:
            for g in initial:
                add(lambda g=g: g, tries=1)
            while len(new) < self.config.population and len(initial) >= 2:
                before = len(new)
                add(lambda: two_point_crossover(*rng.sample(initial, 2), rng))
                if len(new) == before:
                    break
            return [], new

        ranks = self.ranks()
        e, c, ic, m = self.config.counts()
        elites = self._elites(ranks, e)
        pool = [i for i in self.populations[-1] if self.records[i].status == "ok"] or elites \
            or list(range(len(self.records)))
        for _ in range(c):
            add(lambda: two_point_crossover(self._tournament(pool, ranks, rng),
                                            self._tournament(pool, ranks, rng), rng))
        for _ in range(ic):
            add(lambda: two_point_crossover(self._tournament(pool, ranks, rng), rng.choice(initial), rng))
        for _ in range(m):
            add(lambda: mutate(self._tournament(pool, ranks, rng), space, rng))
        return elites, new

    # evaluation --------------------------------------------------------------------------
    def policy(self) -> TimingPolicy:
        """The cost model fitted on the archive's timed records, and its frontier."""
        return TimingPolicy.from_records(self.records, [r.objectives for r in self.frontier()])

    def _submit(self, genome: Genome) -> Future:
        choices = self.space.to_choices(genome)
        if self.config.cost_model and getattr(self.fitness, "takes_timing_policy", False):
            return self.executor.submit(self.fitness, choices, self.policy())
        return self.executor.submit(self.fitness, choices)

    def _evaluate(self, genomes: list[Genome], generation: int, bar: Any) -> list[int]:
        futures: Iterable[Future]
        if isinstance(self.executor, InlineExecutor):
            futures = (self._submit(g) for g in genomes)    # lazily: each sees the records before it
        else:
            futures = [self._submit(g) for g in genomes]
        out = []
        for g, f in zip(genomes, futures):
            rec = _score(g, generation, f)
            if rec.status != "ok":
                log.warning("candidate failed (generation %d): %s -- %s", generation,
                            self.space.to_choices(g), rec.info.get("message"))
            self.records.append(rec)
            out.append(len(self.records) - 1)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(self._postfix(generation), refresh=False)
        return out

    def _postfix(self, generation: int) -> str:
        best = self.best_error(2.0)
        timed = sum(r.info.get("time_source") == "measured" for r in self.records)
        return (f"gen {generation + 1}/{self.config.generations} evals {len(self.records)} "
                f"timed {timed} best@2x {best:.4g} frontier {len(self.frontier())}")

    def run(self, max_generations: int | None = None) -> "GeneticSearch":
        """Run (or continue) until ``config.generations`` generations are finished, the
        minutes budget is spent, or ``max_generations`` more generations have run."""
        cfg = self.config
        start = _time.perf_counter()
        base_elapsed = self.elapsed_s
        bar = None
        if self.progress:
            from tqdm import tqdm
            e, c, ic, m = cfg.counts()
            per = c + ic + m
            first = max(cfg.population, len(self.space.initial()))
            total = first + per * (cfg.generations - 1)
            bar = tqdm(total=total, initial=min(len(self.records), total), unit="eval",
                       desc="tuning", dynamic_ncols=True)
        ran = 0
        try:
            while self.generation < cfg.generations:
                if max_generations is not None and ran >= max_generations:
                    self.stopped = "max_generations"
                    break
                if cfg.minutes is not None and self.elapsed_s >= 60 * cfg.minutes:
                    self.stopped = "minutes"
                    break
                gen = self.generation
                elites, genomes = self.breed(gen)
                if not genomes and gen > 0:
                    log.info("no new genome could be bred: the search space is exhausted")
                    self.stopped = "exhausted"
                    break
                fresh = self._evaluate(genomes, gen, bar)
                self.populations.append(elites + fresh)
                self.elapsed_s = base_elapsed + _time.perf_counter() - start
                ran += 1
                if self.on_generation is not None:
                    self.on_generation(self)
            else:
                self.stopped = "generations"
        finally:
            if bar is not None:
                bar.close()
        return self


def distinct(records: Iterable[Record]) -> list[Record]:
    """The records less those with the time, error and op count of an earlier one (genomes that
    compile to one program, timed once): what a frontier lists."""
    seen, out = set(), []
    for r in records:
        key = (r.time, r.error, r.info.get("ops"))
        if key not in seen:
            seen.add(key)
            out.append(r)
    return out


def _score(genome: Genome, generation: int, future: Future) -> Record:
    """A finished future -> Record; exceptions and non-finite objectives are 'failed'."""
    try:
        res = future.result()
    except Exception as e:  # noqa: BLE001 -- a failing candidate must not stop the search
        return Record(genome, generation, math.inf, math.inf, "failed",
                      {"message": f"{type(e).__name__}: {e}"})
    try:
        t, err = float(res["time"]), float(res["error"])
    except (KeyError, TypeError, ValueError) as e:
        return Record(genome, generation, math.inf, math.inf, "failed",
                      {"message": f"fitness returned {res!r}: needs numeric 'time' and 'error' ({e})"})
    info = {k: v for k, v in res.items() if k not in ("time", "error")}
    if not (math.isfinite(t) and math.isfinite(err)) or t <= 0 or err < 0:
        info["message"] = f"non-finite or invalid objectives: time={t}, error={err}"
        return Record(genome, generation, math.inf, math.inf, "failed", info)
    return Record(genome, generation, t, err, "ok", info)
