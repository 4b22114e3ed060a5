"""Where each smoothing rule breaks: small programs against float64 numerical convolution.

For the programs of :mod:`.stability_reference` (a jump, a kink, a pole, a high power, a
chirp), the smoothed mean of every rule (``mi_bandlimit.RULES``) is compared with the
program's Gaussian convolution ``(f * G_sigma)(mu) = E[f(mu + sigma Z)]``, Z ~ N(0, 1),
computed in float64 by quadrature, as sigma grows from 0 to far beyond the feature size
(1e-4 .. 1e3, log-spaced). Per (program, rule, sigma) the study measures

* **bias**: the mean over replicas minus the reference, RMS over the program's test points;
* **noise**: the standard deviation over replicas (``mc`` draws its samples from a hash of the
  input: replicas are the same point moved by 1..R float32 ulps, i.e. independent draws);
* **NaN**: the fraction of lanes whose mean or variance is not finite, or whose variance is
  negative.

Errors are divided by the output's scale: 1 for bounded programs (values within [-1, 1]), and
``max(|reference|, 1)`` for unbounded ones (relative where the value is large). A rule *breaks*
where the error passes :data:`TOLERANCE`. The same quadrature with the box and tent kernels
(same standard deviation) gives the *kernel mismatch* ``|f * K_box - f * G|`` drawn on the
charts: the part of a box / tent rule's error that is the kernel's, not the rule's.

    python -m mi_bandlimit.tuning stability        # docs/stability_<name>.png + results/stability/
    python -m mi_bandlimit.tuning stability --programs step,fract --out /tmp/st
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from mi_bandlimit.rules import RULES

from mi_bandlimit.timing import machine

from ..paths import COMMAND, DOCS, RESULTS
from .stability_reference import StudyProgram, programs, reference_table

#: sigma = 0, then 1e-4 .. 1e3 at 4 points per decade
SIGMAS = (0.0,) + tuple(float(s) for s in np.logspace(-4, 3, 29))
TOLERANCE = 0.05          # a rule "breaks" where its scaled error passes this
REPLICAS = 8              # lanes per (mu, sigma): independent mc draws
MC_SAMPLES = 8


# ---------------------------------------------------------------------------------------
def replicas(mu: np.ndarray, n: int) -> np.ndarray:
    """``n`` float32 copies of each mu moved by 0..n-1 ulps (independent mc seeds), shape (len(mu), n)."""
    mu = np.asarray(mu, dtype=np.float32)
    out = np.empty((len(mu), n), dtype=np.float32)
    cur = mu.copy()
    for r in range(n):
        out[:, r] = cur
        cur = np.nextafter(cur, np.float32(np.inf))
    return out


@dataclass
class RuleResult:
    """Per (mu, sigma, replica) mean and variance of one rule (float64 arrays)."""

    rule: str
    mean: np.ndarray            # (n_mu, n_sigma, R)
    var: np.ndarray
    error: str | None = None    # the rule could not be built (e.g. an op without it)


def evaluate_rule(prog: StudyProgram, rule: str, mus: Sequence[float], sigmas: Sequence[float],
                  reps: int = REPLICAS, samples: int = MC_SAMPLES) -> RuleResult:
    """The smoothed program's (mean, var) for every (mu, sigma, replica), one Dr.Jit evaluation."""
    import mi_bandlimit as mb
    from drjit.llvm.ad import Float
    M = replicas(np.asarray(mus, dtype=np.float64), reps)                 # (n_mu, R)
    n_mu, n_s = len(mus), len(sigmas)
    mu_l = np.broadcast_to(M[:, None, :], (n_mu, n_s, reps)).ravel()
    s_l = np.broadcast_to(np.asarray(sigmas, dtype=np.float32)[None, :, None], (n_mu, n_s, reps)).ravel()
    try:
        g = mb.smooth(prog.shader, rule=rule, samples=samples)
    except ValueError as e:
        nan = np.full((n_mu, n_s, reps), np.nan)
        return RuleResult(rule, nan, nan, error=str(e))
    mean, var = g.stats(Float(mu_l), sigma=Float(s_l))
    shape = (n_mu, n_s, reps)
    return RuleResult(rule, np.array(mean, dtype=np.float64).reshape(shape),
                      np.array(var, dtype=np.float64).reshape(shape))


# ---------------------------------------------------------------------------------------
# measures
# ---------------------------------------------------------------------------------------
def scale(prog: StudyProgram, ref: np.ndarray) -> np.ndarray:
    """The error's denominator: 1 (bounded programs) or max(|reference|, 1)."""
    ref = np.asarray(ref, dtype=np.float64)
    return np.ones_like(ref) if prog.bounded else np.maximum(np.abs(ref), 1.0)


def measure(prog: StudyProgram, res: RuleResult, ref: np.ndarray) -> dict:
    """Bias, noise, total error (scaled, RMS over the test points) and NaN fraction per sigma.

    ``ref``: (n_mu, n_sigma) reference means. Non-finite lanes count in ``nan`` and are left
    out of bias and noise (a sigma where every lane is NaN has bias = noise = NaN)."""
    m, v = res.mean, res.var
    bad = ~np.isfinite(m) | ~np.isfinite(v) | (v < 0)
    nan_frac = bad.mean(axis=(0, 2))
    mm = np.where(bad, np.nan, m)
    with np.errstate(invalid="ignore"):
        centre = np.nanmean(mm, axis=2) if not bad.all() else np.full(ref.shape, np.nan)
        spread = np.nanstd(mm, axis=2, ddof=1) if mm.shape[2] > 1 else np.zeros(ref.shape)
    sc = scale(prog, ref)
    b = (centre - ref) / sc
    nz = spread / sc

    def rms(a):
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(a)
            cnt = ok.sum(axis=0)
            s = np.where(ok, a * a, 0.0).sum(axis=0)
            return np.where(cnt > 0, np.sqrt(s / np.maximum(cnt, 1)), np.nan)

    bias, noise = rms(b), rms(nz)
    total = np.sqrt(bias ** 2 + noise ** 2)
    worst = np.nanmax(np.sqrt(b ** 2 + nz ** 2), axis=0) if np.isfinite(b).any() else np.full(len(bias), np.nan)
    return {"bias": bias, "noise": noise, "error": total, "max_error": worst, "nan": nan_frac,
            "centre": centre}


def intervals(sigmas: Sequence[float], flags: Sequence[bool]) -> list[tuple[float, float]]:
    """Maximal runs of consecutive True flags as (first sigma, last sigma)."""
    out, start = [], None
    prev = None
    for s, f in zip(sigmas, flags):
        if f and start is None:
            start = s
        if not f and start is not None:
            out.append((start, prev))
            start = None
        prev = s
    if start is not None:
        out.append((start, prev))
    return out


def breakdown(prog: StudyProgram, sigmas: Sequence[float], m: dict, tol: float = TOLERANCE) -> dict:
    """Where a rule breaks: sigma intervals with error > tol or NaN, the worst point, the
    dominant failure (``nan | bias | noise``) and the error at the smallest and largest sigma."""
    err, bias, noise, nan = (np.asarray(m[k]) for k in ("error", "bias", "noise", "nan"))
    broken = (nan > 0) | ~np.isfinite(err) | (err > tol)
    iv = intervals(sigmas, broken.tolist())
    finite = np.isfinite(err)
    k = int(np.nanargmax(np.where(finite, err, -1.0))) if finite.any() else 0
    if nan.any():
        kind = "nan"
    elif not broken.any():
        kind = "ok"
    else:
        sel = broken & finite
        kind = "noise" if np.nanmean(noise[sel] ** 2) > np.nanmean(bias[sel] ** 2) else "bias"
    pos = [i for i, s in enumerate(sigmas) if s > 0]
    return {"broken": iv, "kind": kind, "max_error": float(err[k]) if finite.any() else None,
            "max_at": float(sigmas[k]), "nan_sigmas": [float(s) for s, n in zip(sigmas, nan) if n > 0],
            "error_sigma0": float(err[0]) if finite[0] else None,
            "error_small": float(err[pos[0]]) if pos and finite[pos[0]] else None,
            "error_large": float(err[-1]) if finite[-1] else None,
            "feature": prog.feature}


def _fmt(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "NaN"
    if x == 0:
        return "0"
    return f"{x:.2g}" if (1e-3 <= abs(x) < 1e4) else f"{x:.1e}"


def describe(prog: StudyProgram, rule: str, b: dict, tol: float = TOLERANCE) -> str:
    """One sentence: where the rule breaks on this program (measured)."""
    if b.get("unavailable"):
        return f"{rule}: not available ({b['unavailable']})"
    feat = prog.feature
    if b["kind"] == "ok":
        return (f"{rule}: within {tol:g} for every sigma (worst {_fmt(b['max_error'])} at sigma "
                f"{_fmt(b['max_at'])} = {_fmt(b['max_at'] / feat)} x feature)")
    parts = []
    for lo, hi in b["broken"]:
        if lo == hi:
            parts.append(f"sigma {_fmt(lo)} ({_fmt(lo / feat)} x feature)")
        else:
            parts.append(f"sigma {_fmt(lo)}..{_fmt(hi)} ({_fmt(lo / feat)}..{_fmt(hi / feat)} x feature)")
    what = {"nan": "NaN or negative variance", "bias": "bias", "noise": "noise"}[b["kind"]]
    s = (f"{rule}: breaks ({what}) at {', '.join(parts)}; worst {_fmt(b['max_error'])} at sigma "
         f"{_fmt(b['max_at'])}; at the largest sigma {_fmt(b['error_large'])}")
    if b["nan_sigmas"]:
        s += f"; non-finite output at {len(b['nan_sigmas'])} sigma(s) from {_fmt(min(b['nan_sigmas']))}"
    return s


# ---------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------
@dataclass
class ProgramStudy:
    """Everything measured on one program."""

    program: StudyProgram
    sigmas: tuple[float, ...]
    reference: np.ndarray                       # (n_mu, n_sigma)
    mismatch: dict[str, np.ndarray] = field(default_factory=dict)   # box / tent vs Gaussian
    results: dict[str, RuleResult] = field(default_factory=dict)
    measures: dict[str, dict] = field(default_factory=dict)
    breakdowns: dict[str, dict] = field(default_factory=dict)
    seconds: float = 0.0

    def to_json(self) -> dict:
        p = self.program
        def arr(a):
            return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, dtype=float).ravel()]
        return {"name": p.name, "title": p.title, "feature": p.feature, "bounded": p.bounded,
                "mus": list(p.mus), "sigmas": list(self.sigmas), "note": p.note,
                "reference": [arr(r) for r in self.reference],
                "mismatch": {k: arr(v) for k, v in self.mismatch.items()},
                "rules": {r: {**{k: arr(v) for k, v in m.items() if k != "centre"},
                              "breakdown": self.breakdowns[r],
                              "sentence": describe(p, r, self.breakdowns[r])}
                          for r, m in self.measures.items()},
                "seconds": self.seconds}


def study_program(prog: StudyProgram, sigmas: Sequence[float] = SIGMAS, rules: Sequence[str] = RULES,
                  reps: int = REPLICAS, mismatch: bool = True) -> ProgramStudy:
    """Reference, every rule, measures and breakdowns for one program."""
    t0 = _time.perf_counter()
    mus32 = np.asarray(prog.mus, dtype=np.float32).astype(np.float64)   # what the rules see
    sig32 = np.asarray(sigmas, dtype=np.float32).astype(np.float64)
    ref = reference_table(prog, mus32, sig32)
    st = ProgramStudy(prog, tuple(float(s) for s in sig32), ref)
    if mismatch:
        for k in ("box", "tent"):
            other = reference_table(prog, mus32, sig32, kernel=k)
            d = (other - ref) / scale(prog, ref)
            st.mismatch[k] = np.sqrt(np.mean(d * d, axis=0))
    for r in rules:
        res = evaluate_rule(prog, r, mus32, sig32, reps=reps)
        st.results[r] = res
        if res.error:
            st.measures[r] = {k: np.full(len(sig32), np.nan) for k in ("bias", "noise", "error", "max_error", "nan")}
            st.breakdowns[r] = {"unavailable": res.error, "kind": "unavailable", "broken": [], "nan_sigmas": []}
            continue
        m = measure(prog, res, ref)
        st.measures[r] = m
        st.breakdowns[r] = breakdown(prog, st.sigmas, m)
    st.seconds = _time.perf_counter() - t0
    return st


# ---------------------------------------------------------------------------------------
# charts
# ---------------------------------------------------------------------------------------
COLOURS = {"none": "black", "dorn": "tab:red", "gaussian": "tab:green", "box": "tab:purple",
           "tent": "tab:orange", "mc": "tab:blue"}
FLOOR = 1e-7
NOISE_SHOWN = 1e-4        # noise curves drawn where the noise passes this and a tenth of the error
                          # (float32 ulp effects of the deterministic rules stay hidden)


def chart(st: ProgramStudy, path: Path, tol: float = TOLERANCE) -> Path:
    """Two panels: left, the smoothed value at one test point (reference and every rule) vs
    sigma; right, the scaled error (solid: total; dotted: noise; red X: NaN) vs sigma, with the
    box / tent kernel mismatch, the tolerance and the feature size. sigma = 0 is drawn at the
    left edge (a broken axis)."""
    from mi_bandlimit.figures import pyplot, save
    plt = pyplot()
    prog = st.program
    s = np.asarray(st.sigmas)
    pos = s > 0
    s0 = s[pos].min() / 10.0
    xs = np.where(pos, s, s0)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 5.0), dpi=100)
    i = 1 if len(prog.mus) > 2 else 0       # a test point near the feature
    mu = float(np.float32(prog.mus[i]))
    ax0.plot(xs, st.reference[i], "-", color="grey", lw=5, alpha=0.45, label="reference (float64 convolution)")
    for r, res in st.results.items():
        if res.error:
            continue
        ax0.plot(xs, np.nanmean(res.mean[i], axis=1), "-", color=COLOURS.get(r, "tab:brown"), lw=1.2, marker=".", ms=3,
                 label=r)
    ax0.set_xscale("log")
    if not prog.bounded:
        ax0.set_yscale("symlog", linthresh=1.0)
    ax0.set_xlabel("sigma (leftmost point: sigma = 0)")
    ax0.set_ylabel("smoothed mean (mean of the replicas)")
    ax0.set_title(f"{prog.title} at mu = {mu:.4g}", fontsize=9)
    handles = {}
    top = 1.0
    for r, m in st.measures.items():
        if st.results[r].error:
            continue
        e = np.maximum(np.asarray(m["error"], dtype=float), FLOOR)
        ax1.plot(xs, e, "-", color=COLOURS.get(r, "tab:brown"), lw=1.4, marker="o", ms=3)
        top = max(top, float(np.nanmax(e)) if np.isfinite(e).any() else 0.0)
        nz = np.nan_to_num(np.asarray(m["noise"], dtype=float), nan=0.0)
        err = np.nan_to_num(np.asarray(m["error"], dtype=float), nan=0.0)
        if np.any((nz > NOISE_SHOWN) & (nz > 0.1 * err)):
            h, = ax1.plot(xs, np.maximum(nz, FLOOR), ":", color=COLOURS.get(r, "tab:brown"), lw=1.6)
            handles[f"{r}: noise part"] = h
        bad = np.asarray(m["nan"]) > 0
        if bad.any():
            h, = ax1.plot(xs[bad], np.full(bad.sum(), 2.0 * max(top, 1.0)), "X", color=COLOURS.get(r, "tab:brown"), mec="red", ms=9)
            handles[f"{r}: NaN / negative variance"] = h
    for k, ls in (("box", "--"), ("tent", "-.")):
        if k in st.mismatch:
            h, = ax1.plot(xs, np.maximum(st.mismatch[k], FLOOR), ls, color="grey", lw=1)
            handles[f"{k} kernel vs Gaussian (mismatch)"] = h
    ax1.axhline(tol, color="0.4", lw=0.9, ls=":")
    ax1.text(xs[-1], tol * 1.2, f"tolerance {tol:g}", fontsize=7, color="0.3", ha="right")
    for ax in (ax0, ax1):
        ax.axvline(prog.feature, color="tan", lw=1, ls="--")
        ax.axvspan(s0 / 3, s0 * 3, color="0.93", zorder=0)
        ax.grid(True, which="major", alpha=0.25)
    ax1.text(prog.feature * 1.15, FLOOR * 2, "feature size", fontsize=7, color="tan", rotation=90, va="bottom")
    ax1.set_xscale("log")
    ax1.set_yscale("log")
    ax1.set_ylim(FLOOR / 2, min(1e12, max(10.0, 4.0 * top)))
    ax1.set_xlabel("sigma (leftmost point: sigma = 0)")
    ax1.set_ylabel("error: RMS over test points, " + ("absolute" if prog.bounded else "/ max(|ref|, 1)"))
    ax1.set_title(f"{prog.title}: error vs the float64 Gaussian convolution", fontsize=9)
    h0, l0 = ax0.get_legend_handles_labels()
    fig.legend(h0 + list(handles.values()), l0 + list(handles), loc="lower center", ncol=5, fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, 0.035))
    fig.text(0.5, 0.005, "solid: error (bias and noise); dotted: its noise part; X: non-finite output; "
             "grey: how far the box / tent kernels' own convolution is from the Gaussian's",
             ha="center", fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    return save(fig, path)


# ---------------------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------------------
def summary_markdown(studies: Sequence[ProgramStudy] | Sequence[dict], tol: float = TOLERANCE,
                     image_prefix: str = "") -> str:
    """The text summary: per program, where each rule breaks (from the measurements)."""
    lines = []
    for st in studies:
        d = st if isinstance(st, dict) else st.to_json()
        lines.append(f"### `{d['title']}` (feature size {d['feature']:g})\n")
        if image_prefix is not None:
            lines.append(f"![{d['name']}]({image_prefix}stability_{d['name']}.png)\n")
        lines.append(f"{d['note']}\n")
        for r in RULES:
            if r in d["rules"]:
                lines.append(f"- {d['rules'][r]['sentence']}")
        lines.append("")
    return "\n".join(lines)


def table_markdown(studies: Sequence[dict], tol: float = TOLERANCE) -> str:
    """Rules x programs: the first sigma (in feature units) where the error passes tol, or ok."""
    head = "| program | " + " | ".join(RULES) + " |"
    lines = [head, "|---|" + "---|" * len(RULES)]
    for d in studies:
        cells = []
        for r in RULES:
            b = d["rules"].get(r, {}).get("breakdown", {})
            if b.get("unavailable"):
                cells.append("n/a")
            elif b.get("kind") == "ok":
                cells.append("ok")
            else:
                lo = b["broken"][0][0] if b["broken"] else None
                tag = {"nan": "NaN", "bias": "bias", "noise": "noise"}.get(b.get("kind"), "?")
                cells.append(f"{tag} from {_fmt(lo / d['feature'])}x" if lo else f"{tag} at sigma 0")
        lines.append(f"| `{d['title']}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run(names: Sequence[str] | None = None, docs: Path = DOCS,
        out: Path = RESULTS / "stability", sigmas: Sequence[float] = SIGMAS,
        reps: int = REPLICAS, progress: bool = True) -> dict:
    """Run the study on ``names`` (default all), write ``docs/stability_<name>.png`` and
    ``out/stability.json`` + ``out/summary.md``; returns the JSON content."""
    progs = programs()
    names = list(names or progs)
    unknown = [n for n in names if n not in progs]
    if unknown:
        raise ValueError(f"unknown stability program(s) {unknown}; allowed: {', '.join(progs)}")
    docs, out = Path(docs), Path(out)
    studies = []
    for k, n in enumerate(names):
        st = study_program(progs[n], sigmas, reps=reps)
        chart(st, docs / f"stability_{n}.png")
        studies.append(st.to_json())
        if progress:
            print(f"[stability {k + 1}/{len(names)}] {n}: {st.seconds:.1f} s", file=sys.stderr, flush=True)
    data = {"format": "mi_bandlimit-stability", "version": 1, "date": _dt.datetime.now().isoformat(timespec="seconds"),
            "machine": machine(),
            "tolerance": TOLERANCE, "replicas": reps, "mc_samples": MC_SAMPLES,
            "command": f"{COMMAND} stability" + (f" --programs {','.join(names)}" if names != list(progs) else ""),
            "programs": studies}
    out.mkdir(parents=True, exist_ok=True)
    from ..checkpoint import write_json
    write_json(out / "stability.json", data)
    (out / "summary.md").write_text(table_markdown(studies) + "\n\n" + summary_markdown(studies, image_prefix=None))
    return data


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=f"{COMMAND} stability", description=__doc__.split("\n\n")[0])
    ap.add_argument("--programs", default=None, help="comma-separated subset of: " + ", ".join(
        ("step", "fract", "sign_sin", "pow50", "inv", "sqrt", "tan", "sin_x2", "nested_fract", "select")))
    ap.add_argument("--docs", default=str(DOCS), help="folder of the charts (default docs/)")
    ap.add_argument("--out", default=str(RESULTS / "stability"), help="folder of stability.json")
    ap.add_argument("--replicas", type=int, default=REPLICAS)
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.programs.split(",")] if args.programs else None
    try:
        data = run(names, Path(args.docs), Path(args.out), reps=args.replicas)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table_markdown(data["programs"]))
    print(f"wrote {args.out}/stability.json and {args.docs}/stability_*.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
