"""``python -m mi_bandlimit.tuning report``: rebuild docs/RESULTS.md from the measured results.

::

    python -m mi_bandlimit.tuning report                      # results/ -> docs/RESULTS.md
    python -m mi_bandlimit.tuning report --results results/mini --out docs/RESULTS.md

Reads (each part optional; a missing part is reported with the command that makes it):

* ``results/experiments/`` -- :mod:`.grid` (``run.json``, ``runs/*/summary.json``,
  ``transfer/*/summary.json``, the tuner's ``chart.png`` / ``images.png``);
* ``stability/stability.json`` -- :mod:`.stability` (charts already in docs/), and
  ``flicker/flicker.json`` -- :mod:`.flicker` (``docs/flicker.png``): the run folder's own
  (``tuning/paper_run/stability``, committed with the run) where it has them, else ``results/``'s.

Writes ``docs/RESULTS.md`` and its charts (``docs/results_*.png``; tables :mod:`.report_tables`,
charts :mod:`.report_charts`). Every number in it is read from those files: nothing is typed
in, except the paper's published numbers and its reference implementation's (quoted from
docs/protocol.md, labelled as such).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from mi_bandlimit.figures import montage

from ..paths import COMMAND, DOCS, RESULTS, shown as _shown
from .steps import side_folder
from .report_charts import config_charts, errors_chart, ratios_chart, transfer_chart
from .report_claims import claims_lines, targets_lines, why_lines
from .report_tables import (CACHED_S, PLANAR_CONFIGS, cost_table, g2, medians, medians_table, paper_table,
                            protocol_label, reference_table, split_table, ss_table, summary_table, timing_table,
                            transfer_table)

# ---------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------
def _load(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _summaries(folder: Path) -> list[dict]:
    """Every ``*/summary.json`` under ``folder`` (with its ``_folder``), in name order."""
    out = []
    for p in sorted(Path(folder).glob("*/summary.json")):
        d = _load(p)
        if isinstance(d, dict):
            d["_folder"] = str(p.parent)
            out.append(d)
    return out


def load_results(results: Path) -> dict:
    """run.json, the summary rows and the transfer rows of an experiments folder."""
    results = Path(results)
    meta = _load(results / "run.json") or {}
    rows = sorted(_summaries(results / "runs"), key=_config_order)
    order = {n: i for i, n in enumerate(meta.get("configs", []))}
    return {"meta": meta, "rows": rows, "transfer": _summaries(results / "transfer"), "folder": str(results),
            "order": order}


def _config_order(r: dict):
    from .grid import GEOMETRIES, PAPER_SHADERS, PARALLAX
    c = r.get("config", {})
    g, p, s = c.get("geometry"), c.get("parallax"), c.get("shader")
    return (GEOMETRIES.index(g) if g in GEOMETRIES else 99, PARALLAX.index(p) if p in PARALLAX else 99,
            PAPER_SHADERS.index(s) if s in PAPER_SHADERS else 99, s or "")


# ---------------------------------------------------------------------------------------
# the document
# ---------------------------------------------------------------------------------------
def _rel_path(target: Path, start: Path) -> str:
    return os.path.relpath(Path(target).resolve(), Path(start).resolve()).replace(os.sep, "/")


def _cmd_results(results: Path) -> str:
    default = RESULTS / "experiments"
    return "" if Path(results).resolve() == default.resolve() else f" --results {_shown(results)}"


def _missing(meta: dict, rows: Sequence[dict]) -> list[str]:
    """Lines naming the planned configurations without a finished summary, and how much of the
    paper's 63-configuration grid the run covers."""
    from .grid import paper_grid
    done = {r["name"] for r in rows if r.get("status") == "ok"}
    planned = list(meta.get("configs") or [])
    missing = [n for n in planned if n not in done]
    paper = [c.name for c in paper_grid()]
    have = sum(n in done for n in paper)
    lines = [f"Of the paper's {len(paper)} configurations (7 shaders x 3 parallax mappings x plane, sphere, saddle) "
             f"{have} are finished in this run ({sum(n in done for n in paper if n.split('-')[1] == 'plane')} of "
             f"the {PLANAR_CONFIGS} planar ones)."]
    if missing:
        lines.append(f"Planned but not finished ({len(missing)}; **a partial run**: medians and verdicts below are "
                     "over the finished ones only): " + ", ".join(f"`{n}`" for n in missing) + ".")
    return [" ".join(lines) + "\n"]


def build(results: Path = RESULTS / "experiments", docs: Path = DOCS,
          out: Path | None = None, stability: Path | None = None,
          flicker: Path | None = None, max_montage: int = 12, gallery: bool = True,
          cache: Path | None = None) -> Path:
    """Write ``out`` (default ``docs/RESULTS.md``) and its charts; returns its path.
    ``gallery``: render each configuration's chosen program for the gallery (Mitsuba needed);
    ``cache``: the run's cache, where compact results keep their images (default results/.cache);
    ``stability``, ``flicker``: the studies' folders (default :func:`study_folder`)."""
    docs = Path(docs)
    docs.mkdir(parents=True, exist_ok=True)
    out = Path(out) if out else docs / "RESULTS.md"
    data = load_results(results)
    meta, rows, trows = data["meta"], data["rows"], data["transfer"]
    now = _dt.datetime.now().isoformat(timespec="seconds")
    L: list[str] = []
    L.append("# Results\n")
    L.append(f"Generated by `{COMMAND} report{_cmd_results(results)}` on {now} from "
             f"`{_shown(results)}`. Every number below is read from the result files (measured); "
             "numbers **quoted** from the paper or its reference implementation (docs/protocol.md) are "
             "labelled as such.\n")
    settings = meta.get("settings") or (rows[0].get("settings") if rows else {})
    # each geometry has its own budget (--paper): budgets are not a difference between rows
    used = {json.dumps({k: v for k, v in (r.get("settings") or {}).items() if k not in ("population", "generations")}
                       if settings.get("curved") else r.get("settings"), sort_keys=True)
            for r in rows if r.get("status") == "ok"}
    if len(used) == 1 and not settings.get("curved"):
        settings = {**settings, **json.loads(next(iter(used)))}
    if rows:
        label, mini = protocol_label(settings)
        m = meta.get("machine", {})
        L.append("## The run\n")
        if mini:
            L.append(f"> **Miniature run.** {label}. Such a run checks the pipeline end to end; its numbers are "
                     "not comparable with the paper's.\n")
        else:
            L.append(f"> Protocol: {label}.\n")
        curved = settings.get("curved")
        budget = (f"population {settings.get('population')} x {settings.get('generations')} generations"
                  + (f" on the plane, {curved[0]} x {curved[1]} on the curved geometries" if curved else ""))
        L.append(f"- settings: image {settings.get('width')} x {settings.get('height')} px, {budget}, ground truth "
                 f"{settings.get('gt_spp')} spp, time measure `{settings.get('time_measure')}`"
                 + (" (relative kernel op count, not wall time)" if settings.get("time_measure") == "ops" else
                    " (warm 1-spp render time / plain render time, interleaved)")
                 + f", seed {settings.get('seed')}")
        L.append(f"- machine: {m.get('cpu') or m.get('machine', '?')}, {m.get('cores', '?')} cores; "
                 f"{m.get('platform', '')}; Mitsuba {m.get('mitsuba', '?')}, Dr.Jit {m.get('drjit', '?')}")
        searched = sum((r.get("tuning") or {}).get("elapsed_s") or 0.0 for r in rows)
        based = sum((r.get("tuning") or {}).get("baselines_s") or 0.0 for r in rows)
        moved = sum(t.get("wall_s") or 0.0 for t in trows)
        L.append(f"- grid first started {meta.get('first_started') or meta.get('started', '?')}, last finished "
                 f"{meta.get('finished') or 'not finished'}; time spent: genetic search {searched / 60:.1f} min, "
                 f"baselines {based / 60:.1f} min, geometry transfers {moved / 60:.1f} min (ground truths, "
                 "images and charts not counted)")
        sessions = meta.get("sessions") or []
        if sessions:
            L.append(f"- {len(sessions)} session(s): " + "; ".join(
                f"{x.get('host', '?')} at `{(x.get('commit') or '?')[:12]}` {x.get('started', '?')} to "
                f"{x.get('finished') or 'interrupted'}" for x in sessions[-6:])
                     + (f" (the last 6 of {len(sessions)})" if len(sessions) > 6 else ""))
        if len(used) > 1:
            L.append("- the configurations were tuned with different settings (an extended run): "
                     + "; ".join(f"`{u}`" for u in sorted(used)) + ". Each row's own settings are in its summary.json")
        cmds = meta.get("commands") or [meta.get("command", f"{COMMAND} experiments")]
        L.append("- regenerate: " + ", ".join(f"`{c}`" for c in cmds) + " (into the same folder), then "
                 f"`{COMMAND} report{_cmd_results(results)}`\n")
        n_ok = sum(r.get("status") == "ok" for r in rows)
        L.append(f"{n_ok} of {len(rows)} configurations finished"
                 + (f"; failed: {', '.join(r['name'] for r in rows if r.get('status') != 'ok')}" if n_ok < len(rows) else "")
                 + ".\n")
        L += _missing(meta, rows)
        L.append("## Summary table\n")
        L.append("Errors: RMS over pixels and channels of clamp01(image) - clamp01(ground truth). Times: relative "
                 "to the plain (aliased) shader's 1-spp render. `best <= kx`: the tuned frontier's lowest error "
                 "among programs within k times the plain time (`-`: none that fast), re-timed after the search. "
                 "`dorn2015`: Dorn et al. 2015's rules as published (also a per-node choice of the tuner, as in "
                 "Yang & Barnes 2018, where a run has it); `dorn`: their propagation with this "
                 "project's exact primitives. Equal-error speed-up: supersampling's time at the error of the tuned "
                 "`best <= 2x` (and of all-gaussian), by log-log interpolation of the measured 1..64 spp curve "
                 "(supersampling timed as the faster of one N-spp render and N 1-spp renders), divided by ours; "
                 "no extrapolation: `>=` marks a program better than 64 spp, counted at 64 spp's time (a lower "
                 "bound), `<=` one worse than 1 spp. Ours / dorn2015 (dorn) at its time: our best error within "
                 "that baseline's time / its error. The chosen "
                 "program is the frontier's best at <= 2x (else the fastest); its compile time is Dr.Jit "
                 f"codegen + LLVM, `cached` (under {CACHED_S:g} s) when the kernel came from Dr.Jit's on-disk "
                 "kernel cache (an earlier run compiled it).\n")
        L.append(summary_table(rows) + "\n")
        tc = timing_table(rows)
        if tc:
            L.append("Timing noise: the same program timed twice in one run -- Dorn and the adaptive Gaussian "
                     "everywhere as baselines, and again as the all-same individuals of the search's first "
                     "generation (relative time; the ratio shows how far two measurements of one program "
                     "disagree on this machine):\n")
            L.append(tc + "\n")
        L.append("The supersampling curve (error @ time, relative to the plain render):\n")
        L.append(ss_table(rows) + "\n")
        st = split_table(rows)
        if st:
            L.append("The error split of all-gaussian (docs/protocol.md): rule error = RMS(smoothed - "
                     "footprint-exact), footprint error = RMS(footprint-exact - ground truth), against the "
                     "footprint-exact reference (plugins/reference.py) and its Monte Carlo noise:\n")
            L.append(st + "\n")
        L.append("What each configuration cost and where it ran (wall: the whole step, baselines, re-timing and "
                 "error split included; compile: Dr.Jit codegen + LLVM over every evaluated program and baseline):\n")
        L.append(cost_table(rows) + "\n")
        L.append(f"Each row: `{COMMAND} experiments ... --only <shader> --geometries <geometry> "
                 f"--parallax <parallax>` with the settings above; the tuner's own outputs (frontier.json, "
                 f"chart.png, images.png, choices/) are in `{_shown(results)}/runs/<configuration>/`.\n")
        planar = [r for r in rows if r.get("config", {}).get("geometry") == "plane"]
        L.append("## Medians over the planar configurations\n")
        n_planar = sum(r.get("status") == "ok" for r in planar)
        L.append(f"{n_planar} of the paper's {PLANAR_CONFIGS} planar configurations (7 shaders x 3 parallax "
                 "mappings) are in this run" + (" -- medians over so few are not the paper's medians." if n_planar < PLANAR_CONFIGS else ".") + "\n")
        L.append(medians_table(medians(planar)) + "\n")
        L.append("## The targets\n")
        L.append("Medians over the planar configurations (parallax mappings included):\n")
        L.append("\n".join(targets_lines(planar)) + "\n")
        why = why_lines(planar)
        if why:
            L.append("Why, per parallax mapping (medians; the all-gaussian program's error split into rule error "
                     "and footprint error, each over 16-spp supersampling's error in the same configuration: "
                     "a rule error near 1 means the rules, not the footprint, keep the tuned programs from "
                     "beating supersampling):\n")
            L.append("\n".join(why) + "\n")
        L.append("## The paper's claims, checked\n")
        L.append("\n".join(claims_lines(rows, planar)) + "\n")
        L.append("## Side by side with the paper\n")
        L.append("Rows marked **quoted** are the paper's published numbers (docs/protocol.md); "
                 "rows marked **measured here** come from this run (at its own image size and budget). The "
                 "error ratios to no AA are the more comparable columns when the protocol differs.\n")
        L.append(paper_table(rows) + "\n")
        L.append("The reference implementation of the paper, as measured by the project on a 2-core machine "
                 "(**quoted** from docs/protocol.md; error / no-AA error @ relative time), next to the same uniform "
                 "programs measured here:\n")
        L.append(reference_table(rows) + "\n")
        img1 = errors_chart(rows, docs / "results_errors.png")
        img2 = ratios_chart(rows, docs / "results_ratios.png")
        L.append("## Charts\n")
        for img in (img1, img2):
            if img:
                L.append(f"![{img.stem}]({_rel_path(img, out.parent)})\n")
        ok = [r for r in rows if r.get("status") == "ok"]
        charts = config_charts(rows, docs)
        if charts:
            L.append("One time-error chart per configuration (supplement Fig. 7), a figure per shader: the re-timed "
                     "tuned frontier, supersampling 1..64 spp and the uniform baselines:\n")
            L += [f"![{c.stem}]({_rel_path(c, out.parent)})\n" for c in charts]
        side = side_folder(Path(results), cache)
        ims = [(r["name"], next((p for p in (Path(r["_folder"]) / "images.png", side / "runs" / r["name"] / "images.png")
                                 if p.exists()), Path(r["_folder"]) / "images.png")) for r in ok[:max_montage]]
        m2 = montage(ims, docs / "results_images.png", columns=1, width=9.0)
        if m2:
            L.append("Image grids (ground truth, no AA, the tuned program at <= 2x, Dorn, supersampling at "
                     "the closest time; inset: per-pixel error):\n")
            L.append(f"![image grids]({_rel_path(m2, out.parent)})\n")
        if gallery:
            from .report_gallery import gallery as draw_gallery, rules_line
            g = draw_gallery(rows, settings, docs / "results_gallery.png")
            L.append("## Gallery of the chosen programs\n")
            if g:
                L.append("Each configuration's chosen program (the tuned frontier's best at <= 2x time; caption: "
                         "error @ time), rendered again from its choice file and block-averaged to a thumbnail:\n")
                L.append(f"![gallery]({_rel_path(g, out.parent)})\n")
            L.append("| configuration | chosen program: rules of its approximable nodes | choice file |\n|---|---|---|")
            L += [f"| `{r['name']}` | {rules_line(r)} | `{_shown(Path(r['_folder']) / ((r.get('chosen') or {}).get('choices_file') or '-'))}` |"
                  for r in ok]
            L.append("")
        L.append("## Geometry transfer\n")
        if trows:
            L.append("The frontier tuned on one geometry, re-rendered on another, next to tuning on that "
                     "geometry directly (supplement Fig. 9). Error @ time.\n")
            L.append(transfer_table(trows) + "\n")
            t = transfer_chart(trows, docs / "results_transfer.png")
            if t:
                L.append(f"![geometry transfer]({_rel_path(t, out.parent)})\n")
        else:
            L.append("No transfer in this run (it needs one shader tuned without parallax on two geometries, "
                     "one of them plane, sphere or saddle).\n")
    else:
        L.append(f"No experiment results in `{_shown(results)}` yet: the paper's run is `{COMMAND} experiments "
                 f"--paper` (hours; resumable), a quick one `{COMMAND} experiments --short`, a miniature `--only "
                 "bricks --geometries plane --width 48 --height 32 --population 4 --generations 1`.\n")
    L += _stability_section(stability or study_folder(results, "stability"), docs, out)
    L += _flicker_section(flicker or study_folder(results, "flicker"), docs, out)
    out.write_text("\n".join(L).rstrip() + "\n")
    return out


def _stability_section(folder: Path | None, docs: Path, out: Path) -> list[str]:
    L = ["## Where the rules fail: numerical stability\n"]
    data = _load(Path(folder) / "stability.json") if folder else None
    if not data:
        L.append(f"Not run: `{COMMAND} stability` writes `docs/stability_*.png` and "
                 "`results/stability/stability.json`.\n")
        return L
    from .stability import summary_markdown, table_markdown
    L.append(f"Measured {data.get('date')} on {data.get('machine')}; regenerate with `{data.get('command')}`. "
             f"Each program's smoothed mean under every rule against its float64 numerical Gaussian "
             f"convolution, sigma from 0 to 1e3; error absolute for bounded programs, relative "
             f"(/ max(|reference|, 1)) for unbounded ones, RMS over the program's test points; mc with "
             f"{data.get('mc_samples')} samples, noise from {data.get('replicas')} independent draws. A rule "
             f"*breaks* where the error passes {data.get('tolerance')}. Box and tent are compared with the "
             "Gaussian convolution too: their charts show the kernels' own mismatch, which is the floor of "
             "their error.\n")
    L.append("First sigma (in units of the program's feature size) where each rule breaks, and how:\n")
    L.append(table_markdown(data["programs"]) + "\n")
    from mi_bandlimit.smooth import BIG
    n_nan = sum(len(r.get("breakdown", {}).get("nan_sigmas", [])) for d in data["programs"]
                for r in d["rules"].values())
    n_all = sum(len(d["sigmas"]) * len(d["rules"]) for d in data["programs"])
    L.append("What the engine does at these features (mi_bandlimit/smooth.py): it returns the plain op where "
             "every operand is exact; limits sigma to half the distance to a singularity (1/x, sqrt, tan, "
             "negative and fractional powers; paper section 4.4) -- which is why every rule, by design, "
             "stops following the true convolution of a pole or of sqrt once sigma passes that distance; "
             f"clamps means into the op's range, saturates |mean| at {BIG:g} and the variance at {BIG * BIG:g} "
             "(pow(x, 50) past the saturation), and replaces a NaN mean by the plain value. Measured here: "
             f"non-finite output (or a negative variance) at {n_nan} of {n_all} (program, rule, sigma) "
             "points.\n")
    prefix = _rel_path(docs, out.parent)
    prefix = "" if prefix == "." else prefix + "/"
    L.append(summary_markdown(data["programs"], image_prefix=prefix))
    return L


def _flicker_section(folder: Path | None, docs: Path, out: Path) -> list[str]:
    L = ["## Temporal flicker\n"]
    data = _load(Path(folder) / "flicker.json") if folder else None
    if not data:
        L.append(f"Not run: `{COMMAND} flicker` writes `docs/flicker.png` and `results/flicker/flicker.json`.\n")
        return L
    from .flicker import table_markdown as ftable
    L.append(f"Measured {data.get('date')} on {data.get('machine')}; regenerate with `{data.get('command')}`. "
             f"{data.get('frames')} frames, time step {g2(data.get('dt'))}, {data.get('width')} x {data.get('height')} "
             f"px, ground truth {data.get('gt_spp')} spp per frame. Flicker: RMS over pixels, channels and "
             "consecutive frame pairs of the frame-to-frame difference; the ground truth's own flicker is the "
             "true motion. Excess: RMS of (method's frame difference - ground truth's frame difference), the "
             "flicker that is not motion. Error: mean over frames of the RMS error vs that frame's truth. Time / no AA: "
             f"one frame's render time at {data.get('timing_width', data.get('width'))} x "
             f"{data.get('timing_height', data.get('height'))} px relative to the no-AA render (frozen warm renders, interleaved; "
             "supersampling the faster of one N-spp and N 1-spp renders); ms / frame: wall time of one "
             "frame's render (mi.render, not frozen: it includes tracing the texture).\n")
    L.append(ftable(data) + "\n")
    png = Path(docs) / "flicker.png"
    if png.exists():
        L.append(f"![flicker]({_rel_path(png, out.parent)})\n")
    return L


def study_folder(results: Path, study: str) -> Path:
    """Where the report reads ``study`` (``stability`` or ``flicker``) from: the run folder's own
    ``<results>/<study>/<study>.json`` when the run keeps one (the paper run commits its studies
    beside its configurations), else ``results/<study>`` (the default output of ``tuning <study>``)."""
    own = Path(results) / study
    return own if (own / f"{study}.json").exists() else RESULTS / study


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=f"{COMMAND} report", description=(
        f"Rebuild docs/RESULTS.md from results/. (With a folder, `{COMMAND} report "
        "results/<run>` instead redraws one tuning run's frontier.json, charts and images.)"))
    ap.add_argument("--results", default=str(RESULTS / "experiments"), help="experiments folder")
    ap.add_argument("--stability", default=None, help="folder of stability.json (default: the results "
                                                      "folder's stability/ where it has one, else results/stability)")
    ap.add_argument("--flicker", default=None, help="folder of flicker.json (default: as --stability, flicker/)")
    ap.add_argument("--docs", default=str(DOCS), help="folder for the charts")
    ap.add_argument("--out", default=None, help="the markdown file (default <docs>/RESULTS.md)")
    ap.add_argument("--no-gallery", action="store_true", help="do not render the chosen programs' gallery")
    ap.add_argument("--cache", default=None, help="the run's --cache (images of compact results; default "
                                                  "results/.cache)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    res = Path(args.results)
    if not res.exists():
        print(f"note: {res} does not exist; the report will say so", file=sys.stderr)
    path = build(res, Path(args.docs), Path(args.out) if args.out else None,
                 Path(args.stability) if args.stability else None, Path(args.flicker) if args.flicker else None,
                 gallery=not args.no_gallery, cache=Path(args.cache) if args.cache else None)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
