"""Fit a stripe texture's frequency and phase to a supersampled render of the plain shader.

    python examples/fit_stripes.py [--out docs/inverse_rendering.png] [--steps 100]

Runs ``mi.ad.Adam`` through ``mi.render(scene, params)`` + ``dr.backward`` three ways from a
start 0.18 periods off: the plain shader (its gradient is zero: nothing moves), the smoothed
program at the pixel footprint, and the same with sigma_pixel annealed from 3 px to the
footprint (coarse to fine); then measures, over start offsets, how far each smoothed variant
converges. Draws loss and parameter error per iteration and the final error per start offset.
See docs/differentiable.md.
"""

from __future__ import annotations

import argparse
import time

from mi_bandlimit import figures
from mi_bandlimit import inverse as I

OFFSETS = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.5, 2.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/inverse_rendering.png")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--start", type=float, default=0.18, help="start offset, in periods")
    a = ap.parse_args()
    t0 = time.perf_counter()
    ref = I.target()
    runs = {v: I.fit_variant(v, I.start_point(a.start), ref, a.steps) for v in I.VARIANTS}
    for v, h in runs.items():
        print(f"{v:9s} start {h.values[0]} -> {h.values[-1]}: error {h.error[-1]:.4f} "
              f"({'converged' if h.converged else 'not converged'})")
    reach = I.basin(ref, OFFSETS, a.steps)
    for v, r in reach.items():
        print(f"{v:9s} converges from every start up to {r['reach']:g} periods off; final errors "
              + ", ".join(f"{o:g}: {e:.3f}" for o, e in r["final_error"].items()))
    plt = figures.pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    for v, h in runs.items():
        ax[0].semilogy(h.loss, label=v)
        ax[1].semilogy(h.error[:-1], label=v)
    ax[0].set(title=f"image loss (start {a.start:g} periods off)", xlabel="Adam step", ylabel="MSE")
    ax[1].axhline(I.TOLERANCE, color="gray", ls=":", lw=1)
    ax[1].set(title="parameter error", xlabel="Adam step",
              ylabel="max(|dfreq|/freq, |dphase| in periods)")
    for v, r in reach.items():
        offs, errs = zip(*r["final_error"].items())
        ax[2].semilogy(offs, [max(e, 1e-5) for e in errs], "o-", label=f"{v} (reach {r['reach']:g})")
    ax[2].axhline(I.TOLERANCE, color="gray", ls=":", lw=1)
    ax[2].set(title=f"final error after {a.steps} steps", xlabel="start offset (periods)",
              ylabel="parameter error")
    for x in ax:
        x.legend(fontsize=8)
    fig.tight_layout()
    print("wrote", figures.save(fig, a.out), f"in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
