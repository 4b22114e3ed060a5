"""Temporal flicker of the animated configurations: frame-to-frame differences vs the truth's.

For each animated configuration (``fire`` and ``sin_quadratic`` on the plane, and the
``ripples`` parallax mapping, whose height moves with time), render ``frames`` frames at times
``t_k = k dt`` with every method:

* ``no AA`` -- the plain shader, 1 spp at the pixel centre, box filter;
* ``Dorn`` -- Dorn et al. everywhere (``rule=dorn``), 1 spp;
* ``supersampling`` -- the plain shader at ``ss_spp`` jittered samples, gaussian filter, the
  same sample pattern in every frame; ``supersampling, reseeded`` -- a new seed every frame
  (its noise then flickers too);
* ``tuned`` -- the frontier program at <= 2x time of the configuration's tuning run
  (``results/experiments/runs/<shader>-plane-<parallax>/frontier.json``), or, when no tuning
  result exists, the adaptive Gaussian rule everywhere (``all-gaussian``);
* the ground truth -- the plain shader at ``gt_spp`` jittered samples, the same sample pattern
  in every frame (a still pixel does not change; the truth's flicker is the motion).

Measures (images clamped to [0, 1], as the error protocol does)::

    flicker(m) = RMS over pixels, channels, k of (I_m[k+1] - I_m[k])
    excess(m)  = RMS of ((I_m[k+1] - I_m[k]) - (G[k+1] - G[k]))   # flicker that is not motion
    error(m)   = mean over k of RMS(I_m[k] - G[k])

The truth's own flicker is the true motion (its fixed sample pattern keeps its noise from
flickering). ``excess`` is the temporal aliasing a viewer sees as crawling or popping. Each
method's ``time`` is one frame's render time relative to no AA, timed as the tuner times
(:class:`mi_bandlimit.timing.InterleavedTimer`) at the paper's 480 x 320 (``timing_width`` x
``timing_height``): a 64 x 48 frame renders in about half a millisecond, which times the
machine's scheduler, not the texture (measured: no AA against itself 0.11x to 3.2x).
``frame_s`` is the wall time of one unfrozen frame at the study's own size.

    python -m mi_bandlimit.tuning flicker                       # docs/flicker.png + results/flicker/flicker.json
    python -m mi_bandlimit.tuning flicker --frames 8 --width 32 --height 24 --out /tmp/fl --docs /tmp/fl
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
import time as _time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from mi_bandlimit import measure, scenes
from mi_bandlimit.timing import InterleavedTimer, frozen_render, machine

from ..paths import COMMAND, DOCS, RESULTS

#: (shader, parallax) on the plane
ANIMATED = (("fire", "none"), ("sin_quadratic", "none"), ("checkerboard", "ripples"))
METHODS = ("no AA", "Dorn", "supersampling", "supersampling, reseeded", "tuned")


@dataclass(frozen=True)
class FlickerSettings:
    """Frames and image size of the flicker study."""

    frames: int = 20
    dt: float = 1.0 / 24.0
    t0: float = 0.0
    width: int = 64
    height: int = 48
    gt_spp: int = 256
    ss_spp: int = 16
    timing_width: int = 480
    timing_height: int = 320

    def check(self) -> "FlickerSettings":
        if self.frames < 2:
            raise ValueError(f"frames must be >= 2 (differences need two frames), got {self.frames}")
        for k in ("width", "height", "timing_width", "timing_height"):
            v = getattr(self, k)
            if not isinstance(v, int) or not 4 <= v <= 4096:
                raise ValueError(f"{k} must be an integer in 4..4096, got {v!r}")
        if self.gt_spp < 4 or self.ss_spp < 1:
            raise ValueError(f"gt_spp must be >= 4 and ss_spp >= 1, got {self.gt_spp}, {self.ss_spp}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive time step, got {self.dt}")
        return self

    def times(self) -> list[float]:
        return [self.t0 + k * self.dt for k in range(self.frames)]


# ---------------------------------------------------------------------------------------
# measures (pure numpy)
# ---------------------------------------------------------------------------------------
def _clamp(frames: np.ndarray) -> np.ndarray:
    return np.clip(np.nan_to_num(np.asarray(frames, dtype=np.float64), nan=0.0), 0.0, 1.0)


def flicker(frames: np.ndarray) -> float:
    """RMS over pixels, channels and consecutive pairs of the frame-to-frame difference;
    ``frames`` has shape (K, H, W[, C]) with K >= 2."""
    f = _clamp(frames)
    if f.shape[0] < 2:
        raise ValueError(f"flicker needs at least 2 frames, got {f.shape[0]}")
    d = f[1:] - f[:-1]
    return float(np.sqrt(np.mean(d * d)))


def excess_flicker(frames: np.ndarray, truth: np.ndarray) -> float:
    """RMS of the difference between the method's and the truth's frame-to-frame changes."""
    f, g = _clamp(frames), _clamp(truth)
    if f.shape != g.shape:
        raise ValueError(f"frames {f.shape} and truth {g.shape} differ in shape")
    d = (f[1:] - f[:-1]) - (g[1:] - g[:-1])
    return float(np.sqrt(np.mean(d * d)))


def mean_error(frames: np.ndarray, truth: np.ndarray) -> float:
    """Mean over frames of the per-frame RMS error (clamped)."""
    f, g = _clamp(frames), _clamp(truth)
    if f.shape != g.shape:
        raise ValueError(f"frames {f.shape} and truth {g.shape} differ in shape")
    axes = tuple(range(1, f.ndim))
    return float(np.mean(np.sqrt(np.mean((f - g) ** 2, axis=axes))))


def per_pair(frames: np.ndarray) -> list[float]:
    """The flicker of each consecutive pair (for charts)."""
    f = _clamp(frames)
    d = f[1:] - f[:-1]
    return [float(x) for x in np.sqrt(np.mean(d * d, axis=tuple(range(1, d.ndim))))]


# ---------------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------------
def tuned_choices(results: Path, shader: str, parallax: str, geometry: str = "plane") -> tuple[dict | None, str]:
    """The choice dict of the tuned frontier program at <= 2x time (with the calibrated constants
    of its 'sampled' nodes, as the tuner's own choice files), and where it came from."""
    from .. import checkpoint
    from ..run import pick_at, with_rho_values
    path = Path(results) / "runs" / f"{shader}-{geometry}-{parallax}" / "frontier.json"
    if checkpoint.json_path(path) is None:       # frontier.json, or frontier.json.gz (compact results)
        return None, "all-gaussian (no tuning result)"
    data = checkpoint.read_json(path)
    pick = pick_at(data.get("frontier", []), 2.0)
    if pick is None:
        return None, "all-gaussian (empty frontier)"
    c = data.get("config", {})
    choices = with_rho_values(pick["choices"], pick.get("rho_values"))
    return choices, (f"the frontier's program at <= 2x of a {c.get('width')}x{c.get('height')} tuning "
                     f"(population {c.get('population')}, {data.get('generations')} generations; there "
                     f"error {pick['error']:.4f} @ {pick['time']:.2f}x)")


class _Renderer:
    """One scene per method, the time parameter edited between frames (no recompilation)."""

    def __init__(self, shader: str, parallax: str, settings: FlickerSettings, extra: dict) -> None:
        import mitsuba as mi
        if mi.variant() is None:
            mi.set_variant("llvm_ad_rgb")
        self.mi, self.measure = mi, measure
        params = {"shader": shader, "parallax": parallax, "width": settings.width, "height": settings.height,
                  "time": settings.t0, **{k: str(v) for k, v in extra.items()}}
        self.scene = measure.load_scene(scenes.path("plane"), params)
        self.params = mi.traverse(self.scene)
        keys = [k for k in self.params.keys() if k.endswith("reflectance.time")]
        if len(keys) != 1:
            raise RuntimeError(f"expected one bandlimited texture 'time' parameter, found {keys}")
        self.key = keys[0]

    def frame(self, t: float, spp: int, seed: int) -> np.ndarray:
        # a Python float assigned here is not written through to the texture (Mitsuba 3.9):
        # assign a Dr.Jit Float
        self.params[self.key] = self.mi.Float(t)
        self.params.update()
        return np.asarray(self.measure.render(self.scene, spp=spp, seed=seed), dtype=np.float64)


def _method_params(method: str, settings: FlickerSettings, choices_file: Path | None) -> tuple[dict, int, int]:
    """Scene parameters, samples per pixel and base seed of one method (or ``truth``)."""
    if method == "no AA":
        return dict(measure.NO_AA), 1, 0
    if method == "Dorn":
        return {"rule": "dorn"}, 1, 0
    if method == "tuned":
        return {"rule": choices_file or "gaussian"}, 1, 0
    if method in ("supersampling", "supersampling, reseeded"):
        return {**measure.SUPERSAMPLING, "spp": min(settings.ss_spp, 64)}, settings.ss_spp, 5000
    if method == "truth":
        return {**measure.GROUND_TRUTH, "spp": min(settings.gt_spp, 64)}, settings.gt_spp, 9000
    raise ValueError(f"unknown method {method!r}; allowed: {', '.join(METHODS)}, truth")


def render_frames(shader: str, parallax: str, settings: FlickerSettings, method: str,
                  choices_file: Path | None = None) -> tuple[np.ndarray, float]:
    """Frames (K, H, W, C) of one method and the mean wall time per frame (s)."""
    params, spp, base = _method_params(method, settings, choices_file)
    r = _Renderer(shader, parallax, settings, params)
    r.frame(settings.t0, spp, base)          # compile outside the clock
    step = 1 if method == "supersampling, reseeded" else 0
    out, t0 = [], _time.perf_counter()
    for k, t in enumerate(settings.times()):
        out.append(r.frame(t, spp, base + step * k))
    return np.stack(out), (_time.perf_counter() - t0) / settings.frames


def relative_time(shader: str, parallax: str, settings: FlickerSettings, method: str, timer: InterleavedTimer,
                  choices_file: Path | None = None) -> float:
    """One frame's render time / the no-AA render's, by the project's protocol (frozen warm
    renders, interleaved; supersampling: the faster of one N-spp and N 1-spp renders), at the
    timing size (``timer``'s reference must be the no-AA render at that size: :func:`timing_size`)."""
    settings = timing_size(settings)
    params, spp, _ = _method_params(method, settings, choices_file)
    r = _Renderer(shader, parallax, settings, params)
    if spp == 1:
        return timer.relative(r.scene, frozen_render(1))["time"]
    one = _Renderer(shader, parallax, settings, {**params, "spp": 1})
    return timer.supersampling(r.scene, frozen_render(spp), spp, one.scene, frozen_render(1))["time"]


def timing_size(settings: FlickerSettings) -> FlickerSettings:
    """``settings`` with its image size replaced by the timing size."""
    return replace(settings, width=settings.timing_width, height=settings.timing_height)


def study_config(shader: str, parallax: str, settings: FlickerSettings, results: Path,
                 work: Path, progress: bool = True) -> dict:
    """All methods on one configuration; returns its measures and one difference image each."""
    choices, source = tuned_choices(results, shader, parallax)
    cfile = None
    if choices is not None:
        cfile = Path(work) / f"{shader}-plane-{parallax}.choices.json"
        cfile.parent.mkdir(parents=True, exist_ok=True)
        cfile.write_text(json.dumps(choices))
    truth, t_truth = render_frames(shader, parallax, settings, "truth")
    res = {"shader": shader, "parallax": parallax, "name": f"{shader}-plane-{parallax}",
           "truth": {"flicker": flicker(truth), "per_pair": per_pair(truth), "frame_s": t_truth},
           "tuned_source": source, "methods": {}}
    diffs = {"ground truth": _diff(truth)}
    timer = InterleavedTimer(_Renderer(shader, parallax, timing_size(settings), dict(measure.NO_AA)).scene)
    for m in METHODS:
        t0 = _time.perf_counter()
        frames, ft = render_frames(shader, parallax, settings, m, cfile)
        res["methods"][m] = {"flicker": flicker(frames), "excess": excess_flicker(frames, truth),
                             "error": mean_error(frames, truth), "per_pair": per_pair(frames), "frame_s": ft,
                             "time": relative_time(shader, parallax, settings, m, timer, cfile)}
        diffs[m] = _diff(frames)
        if progress:
            print(f"  {res['name']} {m}: flicker {res['methods'][m]['flicker']:.4f} (truth "
                  f"{res['truth']['flicker']:.4f}), excess {res['methods'][m]['excess']:.4f} "
                  f"[{_time.perf_counter() - t0:.1f} s]", file=sys.stderr, flush=True)
    res["_diffs"] = diffs
    return res


def _diff(frames: np.ndarray) -> np.ndarray:
    """|I[1] - I[0]| averaged over channels (the first pair), for the figure."""
    f = _clamp(frames)
    d = np.abs(f[1] - f[0])
    return d.mean(axis=2) if d.ndim == 3 else d


# ---------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------
def figure(studies: Sequence[dict], path: Path) -> Path:
    """One row per configuration: bars (flicker vs truth's, excess) and the first frame
    difference of the truth and of each method."""
    from mi_bandlimit.figures import pyplot, save
    plt = pyplot()
    n = len(studies)
    cols = 2 + len(METHODS)
    fig, axes = plt.subplots(n, cols, figsize=(2.3 * cols + 1.5, 2.5 * n + 0.4), dpi=100, squeeze=False,
                             gridspec_kw={"width_ratios": [2.2] + [1] * (cols - 1)})
    colours = {"no AA": "black", "Dorn": "tab:red", "supersampling": "grey", "supersampling, reseeded": "silver",
               "tuned": "tab:blue"}
    short = {"supersampling": "SS", "supersampling, reseeded": "SS\nreseeded"}
    for row, st in zip(axes, studies):
        ax = row[0]
        x = np.arange(len(METHODS))
        fl = [st["methods"][m]["flicker"] for m in METHODS]
        ex = [st["methods"][m]["excess"] for m in METHODS]
        ax.bar(x - 0.2, fl, 0.4, color=[colours[m] for m in METHODS], label="flicker")
        ax.bar(x + 0.2, ex, 0.4, color=[colours[m] for m in METHODS], alpha=0.45, hatch="//", label="excess")
        ax.axhline(st["truth"]["flicker"], color="tab:green", lw=1.2, ls="--", label="truth's flicker")
        ax.set_xticks(x)
        ax.set_xticklabels([short.get(m, m) for m in METHODS], fontsize=7)
        ax.set_title(st["name"], fontsize=8)
        ax.tick_params(axis="y", labelsize=7)
        ax.legend(fontsize=6)
        vmax = max(float(d.max()) for d in st["_diffs"].values()) or 1.0
        for ax, (label, d) in zip(row[1:], st["_diffs"].items()):
            ax.imshow(d, cmap="magma", vmin=0, vmax=vmax, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"|frame 1 - frame 0|\n{label}", fontsize=7)
    fig.suptitle("temporal flicker (solid: RMS frame-to-frame difference; hatched: excess over the truth's)",
                 fontsize=9)
    fig.tight_layout()
    return save(fig, path)


def table_markdown(data: dict) -> str:
    """Configurations x methods: flicker (/ truth's), excess, mean error, time (relative to no
    AA, the project's timing protocol) and wall time per frame."""
    lines = ["| configuration | method | flicker | flicker / truth's | excess (not motion) | mean error | "
             "time / no AA | ms / frame |", "|" + "---|" * 8]
    for st in data["configs"]:
        tf = st["truth"]["flicker"]
        lines.append(f"| `{st['name']}` | ground truth ({data['gt_spp']} spp) | {tf:.4f} | 1.00 | 0 | 0 | - | "
                     f"{1e3 * st['truth']['frame_s']:.1f} |")
        for m in METHODS:
            r = st["methods"][m]
            label = {"supersampling": f"supersampling {data['ss_spp']} spp",
                     "supersampling, reseeded": f"supersampling {data['ss_spp']} spp, new seed per frame",
                     "tuned": f"tuned: {st['tuned_source']}"}.get(m, m)
            lines.append(f"| | {label} | {r['flicker']:.4f} | {r['flicker'] / tf if tf else float('nan'):.2f} | "
                         f"{r['excess']:.4f} | {r['error']:.4f} | {_times(r.get('time'))} | "
                         f"{1e3 * r['frame_s']:.1f} |")
    return "\n".join(lines)


def _times(t: float | None) -> str:
    return "-" if t is None else f"{t:.2f}x"


def run(configs: Sequence[tuple[str, str]] = ANIMATED, settings: FlickerSettings = FlickerSettings(),
        results: Path = RESULTS / "experiments", out: Path = RESULTS / "flicker",
        docs: Path = DOCS, progress: bool = True, command: str | None = None) -> dict:
    """The flicker study; writes ``out/flicker.json`` and ``docs/flicker.png``."""
    settings.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    studies = []
    for k, (s, p) in enumerate(configs):
        if progress:
            print(f"[flicker {k + 1}/{len(configs)}] {s}-plane-{p}: {settings.frames} frames x "
                  f"{len(METHODS) + 1} methods", file=sys.stderr, flush=True)
        studies.append(study_config(s, p, settings, results, out, progress))
    figure(studies, Path(docs) / "flicker.png")
    data = {"format": "mi_bandlimit-flicker", "version": 1, "date": _dt.datetime.now().isoformat(timespec="seconds"),
            "machine": machine(), **asdict(settings),
            "command": command or f"{COMMAND} flicker",
            "configs": [{k: v for k, v in st.items() if not k.startswith("_")} for st in studies]}
    from ..checkpoint import write_json
    write_json(out / "flicker.json", data)
    return data


def main(argv: Sequence[str] | None = None) -> int:
    import shlex
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog=f"{COMMAND} flicker", description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", default=None,
                    help="comma-separated shader:parallax on the plane (default fire:none,sin_quadratic:none,"
                         "checkerboard:ripples)")
    d = FlickerSettings()
    ap.add_argument("--frames", type=int, default=d.frames)
    ap.add_argument("--dt", type=float, default=d.dt, help="time step between frames (default 1/24)")
    ap.add_argument("--width", type=int, default=d.width)
    ap.add_argument("--height", type=int, default=d.height)
    ap.add_argument("--gt-spp", type=int, default=d.gt_spp)
    ap.add_argument("--ss-spp", type=int, default=d.ss_spp)
    ap.add_argument("--timing-width", type=int, default=d.timing_width,
                    help="image size of the interleaved timing (default 480 x 320, the paper's)")
    ap.add_argument("--timing-height", type=int, default=d.timing_height)
    ap.add_argument("--results", default=str(RESULTS / "experiments"),
                    help="experiments folder whose tuning results give the 'tuned' program")
    ap.add_argument("--out", default=str(RESULTS / "flicker"))
    ap.add_argument("--docs", default=str(DOCS))
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    try:
        configs = ANIMATED
        if args.configs:
            from mi_bandlimit import shaders as sh
            configs = []
            for item in args.configs.split(","):
                s, _, p = item.strip().partition(":")
                p = p or "none"
                if s not in sh.NAMES or p not in sh.PARALLAX:
                    raise ValueError(f"bad configuration {item!r}: shader:parallax with a shader of "
                                     f"{', '.join(sh.NAMES)} and a parallax of {', '.join(sh.PARALLAX)}")
                configs.append((s, p))
        settings = FlickerSettings(frames=args.frames, dt=args.dt, width=args.width, height=args.height,
                                   gt_spp=args.gt_spp, ss_spp=args.ss_spp, timing_width=args.timing_width,
                                   timing_height=args.timing_height).check()
        data = run(configs, settings, Path(args.results), Path(args.out), Path(args.docs), not args.quiet,
                   command=(f"{COMMAND} flicker " + " ".join(shlex.quote(a) for a in argv)).strip())
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table_markdown(data))
    print(f"wrote {args.out}/flicker.json and {args.docs}/flicker.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
