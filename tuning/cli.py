"""Command line: ``python -m mi_bandlimit.tuning <command>`` (console script ``mi-bandlimit-tune``).

::

    python -m mi_bandlimit.tuning tune --shader bricks --geometry plane --parallax none \\
        --out results/bricks-plane-none
    python -m mi_bandlimit.tuning tune ... --short     # population 10 x 5 generations (or --minutes M)
    python -m mi_bandlimit.tuning tune ... --resume    # continue after an interruption
    python -m mi_bandlimit.tuning transfer --from results/bricks-plane-none --geometry sphere \\
        --out results/bricks-plane-to-sphere [--against results/bricks-sphere-none]
    python -m mi_bandlimit.tuning compare results/a-short results/a-full --labels short full --out s.png
    python -m mi_bandlimit.tuning report results/bricks-plane-none   # redraw one run's charts and images

The experiments (:mod:`mi_bandlimit.tuning.experiments`), each with its own ``--help``::

    python -m mi_bandlimit.tuning experiments --paper  # the paper's 63 configurations (hours; resumable)
    python -m mi_bandlimit.tuning experiments --short  # the experiment grid, short tuning
    python -m mi_bandlimit.tuning report --results tuning/paper_run   # docs/RESULTS.md
    python -m mi_bandlimit.tuning stability            # where each rule breaks
    python -m mi_bandlimit.tuning flicker              # temporal flicker of animated shaders
    python -m mi_bandlimit.tuning bench                # wall time, evaluations, compile time of tunings
"""

from __future__ import annotations

import argparse
import logging
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

from . import checkpoint
from .paths import COMMAND
from .run import UsageError
from .search import SearchConfig

FULL = (40, 20)
SHORT = (10, 5)


def _problem_args(p: argparse.ArgumentParser, geometry_required: bool = True) -> None:
    p.add_argument("--geometry", required=geometry_required, help="plane | sphere | saddle | hyperboloid")
    p.add_argument("--width", type=int, default=None, help="image width (default: the fitness default)")
    p.add_argument("--height", type=int, default=None, help="image height")
    p.add_argument("--gt-spp", type=int, default=None, help="ground-truth samples per pixel (default 1024)")
    p.add_argument("--repeats", type=int, default=None, help="interleaved timing repeats per candidate")
    p.add_argument("--time-measure", choices=("render", "ops"), default=None,
                   help="render: warm 1-spp render time / plain's, interleaved (default; a transfer "
                        "keeps the source's); "
                        "ops: kernel op count / plain's (deterministic, for tests)")
    p.add_argument("--cache", default=None, help="ground-truth cache folder (default results/.cache)")
    p.add_argument("--scheduler", default=None,
                   help="dask.distributed scheduler ADDRESS: evaluate candidates on that cluster")
    p.add_argument("--no-images", action="store_true", help="skip images.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=COMMAND, description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)

    t = sub.add_parser("tune", help="genetic search for per-node rules on a time/error Pareto frontier")
    t.add_argument("--shader", required=True)
    t.add_argument("--parallax", default="none", help="none | ripples | spheres")
    t.add_argument("--out", required=True, help="output folder")
    _problem_args(t)
    t.add_argument("--short", action="store_true", help=f"short tuning: population {SHORT[0]} x {SHORT[1]} generations")
    t.add_argument("--minutes", type=float, default=None, help="stop after the generation that passes M minutes")
    t.add_argument("--population", type=int, default=None)
    t.add_argument("--generations", type=int, default=None)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    t.add_argument("--time-all", action="store_true",
                   help="time every candidate for real (default: the per-scene cost model gives "
                        "candidates clearly off the frontier a predicted time; frontier points are "
                        "always timed, and re-timed after the search)")
    t.add_argument("--mc-budget", type=float, default=2.0,
                   help="most Monte Carlo samples per node on average a program may use (default 2; "
                        "0 = unlimited): the mc rule's kernels compile slowly")

    tr = sub.add_parser("transfer", help="re-render a tuned frontier on another geometry")
    tr.add_argument("--from", dest="source", required=True, help="folder of a tuning run")
    tr.add_argument("--out", required=True)
    tr.add_argument("--against", default=None, help="folder of the target geometry's own tuning (charted too)")
    _problem_args(tr)

    c = sub.add_parser("compare", help="chart several runs' frontiers together (short vs full)")
    c.add_argument("runs", nargs="+")
    c.add_argument("--labels", nargs="+", default=None)
    c.add_argument("--out", required=True, help="chart file (.png)")

    r = sub.add_parser("report", help="redraw frontier.json, charts and images from a checkpoint; without a "
                                      "folder: rebuild docs/RESULTS.md from results/")
    r.add_argument("folder")
    r.add_argument("--no-images", action="store_true")
    for name, (_, what) in OWN_OPTIONS.items():
        sub.add_parser(name, add_help=False, help=f"{what}: {COMMAND} {name} --help")
    return ap


#: commands with their own options: module (under this package) and what it does
OWN_OPTIONS = {"experiments": (".experiments.grid", "the experiment grid"),
               "stability": (".experiments.stability", "where each smoothing rule breaks"),
               "flicker": (".experiments.flicker", "temporal flicker of animated shaders"),
               "bench": (".bench", "wall time, evaluations and compile time of short and full tunings")}


@contextmanager
def _executor(address: str | None) -> Iterator:
    if not address:
        yield None
        return
    try:
        from distributed import Client
    except ImportError as e:  # pragma: no cover - dask is a dependency
        raise UsageError("--scheduler needs dask.distributed (pip install 'dask[distributed]')") from e
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as e:
        raise UsageError(f"cannot reach the dask scheduler at {address!r}: {e}") from e
    try:
        yield client.get_executor()
    finally:
        client.close()


def _fitness(args: argparse.Namespace, shader: str, parallax: str, geometry: str,
             defaults: dict | None = None):
    """The render fitness; options not given on the command line come from ``defaults``
    (a transfer takes the source run's image size, time and ground-truth protocol)."""
    from .fitness import Problem, RenderFitness
    d = {k: v for k, v in (defaults or {}).items() if k in ("width", "height", "gt_spp", "time", "time_measure")}
    given = {k: v for k, v in (("width", args.width), ("height", args.height), ("gt_spp", args.gt_spp),
                               ("repeats", args.repeats), ("time_measure", args.time_measure)) if v is not None}
    problem = Problem(shader=shader, geometry=geometry, parallax=parallax, **{**d, **given})
    return RenderFitness(problem, cache=args.cache)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] and argv[0] in OWN_OPTIONS:
        import importlib
        module = importlib.import_module(OWN_OPTIONS[argv[0]][0], __package__)
        return module.main(argv[1:])
    if argv[:1] == ["report"] and (len(argv) == 1 or argv[1].startswith("--") and argv[1] != "--no-images"):
        from .experiments.report import main as report_main   # no folder: docs/RESULTS.md
        return report_main(argv[1:])
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        return _main(args)
    except (UsageError, checkpoint.CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def _main(args: argparse.Namespace) -> int:
    from . import run
    if args.command == "compare":
        path = run.compare([Path(r) for r in args.runs], args.labels, Path(args.out))
        print(f"wrote {path}")
        return 0
    if args.command == "report":
        return _report(Path(args.folder), images=not args.no_images)
    if args.command == "tune":
        pop, gens = SHORT if args.short else FULL
        cfg = SearchConfig(population=args.population or pop, generations=args.generations or gens,
                           seed=args.seed, minutes=args.minutes, cost_model=not args.time_all)
        try:
            cfg.check()
        except ValueError as e:
            raise UsageError(str(e)) from None
        fitness = _fitness(args, args.shader, args.parallax, args.geometry)
        with _executor(args.scheduler) as ex:
            res = run.tune(fitness, Path(args.out), cfg, resume=args.resume, executor=ex,
                           progress=not args.quiet, images=not args.no_images,
                           mc_budget=args.mc_budget if args.mc_budget > 0 else None)
        _summary(res, Path(args.out))
        return 0
    if args.command == "transfer":
        src = run.load_run(Path(args.source))
        c = src["config"]
        fitness = _fitness(args, c["shader"], c["parallax"], args.geometry, defaults=c)
        with _executor(args.scheduler) as ex:
            res = run.transfer(fitness, Path(args.source), Path(args.out),
                               Path(args.against) if args.against else None, executor=ex,
                               images=not args.no_images)
        ok = [p for p in res["frontier"] if p.get("status") == "ok"]
        print(f"transferred {len(ok)}/{len(res['frontier'])} programs to {args.geometry}; wrote {args.out}")
        return 0
    raise UsageError(f"unknown command {args.command!r}")  # pragma: no cover - argparse checks


def _report(folder: Path, images: bool = True) -> int:
    from . import run
    from .fitness import Problem, RenderFitness
    from .search import GeneticSearch
    data = checkpoint.load(folder)
    if data is None:
        raise UsageError(f"{folder} holds no checkpoint.json")
    c = data["config"]
    problem = Problem.from_config(c)
    fitness = RenderFitness(problem)
    from mi_bandlimit import MC_SAMPLES
    space = run.SearchSpace.from_program(fitness.program(), c.get("samples") or MC_SAMPLES,
                                         exclude_rhos=c.get("exclude_rhos", ()))
    if space.describe() != c.get("genome"):
        raise UsageError(f"the program of {c.get('shader')} changed since {folder} was tuned; its node ids no longer match")
    s = GeneticSearch(space, fitness, SearchConfig(population=c["population"], seed=c["seed"]))
    s.load_state(data["search"])
    points = run.write_outputs(folder, s, data["baselines"], c, fitness.program().name)
    if images:
        run.write_images(folder, fitness, points, data["baselines"], c)
    print(f"wrote {folder}/frontier.json ({len(points)} frontier programs) and charts")
    return 0


def _summary(res: dict, out: Path) -> None:
    b = res["baselines"]
    plain = b.get("plain", {}).get("error")
    print(f"{res['generations']} generations, {res['evaluations']} evaluations "
          f"({res['failed']} failed) in {res['elapsed_s'] / 60:.1f} min; frontier of {len(res['frontier'])}")
    if plain:
        best = res["best_error_at_2x"]
        at2 = f"{best:.4f} ({best / plain:.2f}x no AA)" if best is not None else "none evaluated"
        print(f"no AA error {plain:.4f}; best at <= 2x time: {at2}")
    for name in ("dorn", "gaussian", "box"):
        p = b.get(name, {})
        if p.get("status") == "ok":
            print(f"  {name:9s} everywhere: error {p['error']:.4f} at {p['time']:.2f}x")
    print(f"wrote {out}/frontier.json, {out}/chart.png, {out}/choices/")
