"""Cov(c, a - b) of select(c, a, b) by the cross-series of two perturbed phases (fire's beat).

c, a and b are perturbed-phase regions (:mod:`.jacobi`): with z their phase inputs
(Z = (X_c, Y_c, X_a, Y_a, ...), jointly Gaussian: means, variances, covariances from the affine
gradients), each is a sum of terms Re[G_t e^{i theta_t(Z)}] (G_t = A_t + i B_t, theta_t = 2 pi k
(X + c) + n (g Y + d)), and for a term t of c and s of a (or b)

    Cov(Re G e^{i theta}, Re D e^{i psi}) = 1/2 Re[G D e^{i (m_theta + m_psi)}] (e^{-V+ / 2} - e^{-(Vt + Vs) / 2})
                                          + 1/2 Re[G conj(D) e^{i (m_theta - m_psi)}] (e^{-V- / 2} - ...),

V+- = Var(theta +- psi) = Vt + Vs +- 2 Cov(theta, psi) (the joint characteristic function; exact
under the Gaussian model of Z; here from the angles' affine gradients, :func:`beat_covariance`). Where the footprint is wide along an input that both phases read
affinely (fire: v, in the condition's sin(v + 55), period 2 pi, and in the palettes' v / 6,
period 6), only pairs whose frequency along that input nearly cancels survive: their beat
(period 1 / |1/6 - 1/(2 pi)| = 133 in v) keeps the condition and the palettes correlated over
footprints far wider than either period, where every term of Stein's expansion
(:mod:`.select_mix`) has died out. Those pairs are chosen on the host: |1/2 G D| above
:data:`PAIR_TOL` and the frequency along each such input below :data:`CUT` (radians per unit).
The series replaces the Stein covariance where that input's sd reaches :data:`SWITCH` (one
per-packet branch for a colour's channels). Measured on fire (docs/fire.md, rounds 8 and 9):
rule error 0.0115 -> 0.0049 at these settings (284-308 pairs per channel; 0.0066 at CUT 2,
SWITCH 1, at 0.85x this time), 0.0038 with PAIR_TOL 2e-3 at 1.2x it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr

from ..ir import Program
from . import select_beat_runs
from .branch import choose
from .regions import affine_of

PAIR_TOL = 3e-3     # |1/2 G_t D_s| below this: the pair is dropped (docs/fire.md, round 9)
CUT = 4.0           # a kept pair's frequency (radians per unit) along each shared affine input
SWITCH = 0.4        # that input's sd from which the series replaces Stein's covariance
RECURRENT = False   # the pairs by recurrences (:mod:`.select_beat_runs`) where in range; off:
                    # no time gained on fire's render (docs/fire.md, round 9), more kernel ops
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class BeatPairs:
    """Host data of one select: the shared inputs (names), and per kept pair
    (t, s, which, sign, re, im): term t of c's series, term s of the branches' series
    (:func:`_difference`: a - b on a's tables, which 0, or a's and -b's, which 0 and 1), sign +1
    (theta + psi) or -1 (theta - psi), re + i im = 1/2 G_t (D_s or conj D_s)."""

    inputs: tuple[str, ...]
    pairs: tuple[tuple[int, int, int, int, float, float], ...]


def _input_weights(program: Program, ph) -> tuple[dict, dict, frozenset]:
    """(X's, Y's) weights on the program inputs they are affine in, and the inputs a
    non-affine part depends on (no frequency can be assigned along those)."""
    wx: dict = {}
    free: set = set()
    for j, w in ph.xs:
        alpha, _, base = affine_of(program, j)
        node = program.nodes[base]
        if node.op == "input":
            wx[node.name] = wx.get(node.name, 0.0) + w * alpha
        else:
            free |= set(program.nodes[j].deps)
    wy: dict = {}
    y = program.nodes[ph.y]
    if y.op == "input":
        wy[y.name] = ph.g
    else:
        free |= set(y.deps)
    return wx, wy, frozenset(free)


def beat_pairs(program: Program, jf_c, jf_a, jf_b) -> BeatPairs | None:
    """The kept pairs of a select's condition region ``jf_c`` and branch regions ``jf_a``,
    ``jf_b`` (:class:`.jacobi.JacobiFit`, one-phase regions), or None where no input is read
    affinely by the condition and a branch (then no beat survives a wide footprint)."""
    weights = [_input_weights(program, jf.phase) for jf in (jf_c, jf_a, jf_b)]
    free = frozenset().union(*(w[2] for w in weights))
    touched = [set(w[0]) | set(w[1]) for w in weights]
    shared = sorted((touched[0] & (touched[1] | touched[2])) - free)
    if not shared:
        return None

    def freq(w, k: int, n: int) -> list:
        wx, wy, _ = w
        return [TWO_PI * k * wx.get(i, 0.0) + n * wy.get(i, 0.0) for i in shared]
    branches = _difference(jf_a, jf_b)
    pairs = []
    for t, (k, n, A, B, *_) in enumerate(jf_c.terms):
        f_t = freq(weights[0], k, n)
        for which, terms in branches:
            for s, (m, l, C, D) in enumerate(terms):
                if 0.5 * math.hypot(A, B) * math.hypot(C, D) < PAIR_TOL:
                    continue
                f_s = freq(weights[1 + which], m, l)
                for sign in (1, -1):
                    if all(abs(a + sign * b) < CUT for a, b in zip(f_t, f_s)):
                        # G D (sign +1) or G conj(D) (-1), halved
                        re = 0.5 * (A * C - sign * B * D)
                        im = 0.5 * (A * D * sign + B * C)
                        pairs.append((t, s, which, sign, re, im))
    return BeatPairs(tuple(shared), tuple(pairs)) if pairs else None


def _difference(jf_a, jf_b) -> list:
    """[(which, [(m, l, C, D)])]: the series of a - b. Where b's phase is a's shifted by a
    constant (the same inputs, b, g, d, uniform terms and terms: fire's s2 = s1 + 1.5), one
    series on a's tables, D_s = G_a,s - G_b,s e^{2 pi i m (c_b - c_a)}; else a's and -b's."""
    pa, pb = jf_a.phase, jf_b.phase
    same = ((pa.xs, pa.y, pa.b, pa.g, pa.d, pa.uniform_terms) == (pb.xs, pb.y, pb.b, pb.g, pb.d, pb.uniform_terms)
            and [t[:2] for t in jf_a.terms] == [t[:2] for t in jf_b.terms])
    if not same:
        return [(0, [t[:4] for t in jf_a.terms]), (1, [(m, l, -C, -D) for m, l, C, D, *_ in jf_b.terms])]
    out = []
    for (m, l, C, D, *_), (_, _, Cb, Db, *_) in zip(jf_a.terms, jf_b.terms):
        turn = complex(math.cos(TWO_PI * m * (pb.c - pa.c)), math.sin(TWO_PI * m * (pb.c - pa.c)))
        diff = complex(C, D) - complex(Cb, Db) * turn
        out.append((m, l, diff.real, diff.imag))
    return [(0, out)]


def _terms(phase, used: set) -> dict:
    """Per used term index: (cos, sin) of its mean angle (the region's rotation tables), the
    angle's affine gradient 2 pi k gX + n g gY (lists over the factor's columns) and its own
    attenuation e^{-|grad|^2 / 2}."""
    jf, tx, ty, gx, gy = phase
    g = jf.phase.g
    n_cols = len(gx if gx is not None else gy) if (gx, gy) != (None, None) else 0
    gx = gx if gx is not None else [0.0] * n_cols
    gy = gy if gy is not None else [0.0] * n_cols
    out = {}
    for t in sorted(used):
        k, n = jf.terms[t][0], jf.terms[t][1]
        grad = [(TWO_PI * k) * a + (n * g) * b for a, b in zip(gx, gy)]
        att = dr.exp(-0.5 * sum(x * x for x in grad))
        out[t] = (*select_beat_runs.angle(tx, ty, k, n), grad, att)
    return out


def beat_covariance(beat: BeatPairs, tc: dict, ts: list):
    """Cov(c, a - b) by the kept pairs (module docstring). ``tc``, ``ts`` (a's, b's):
    :func:`_terms` of the condition's and the branches' regions. The variances of the
    angles come from their affine gradients, Var(theta +- psi) = |grad theta +- grad psi|^2 (the
    large parts of a beat's two frequencies cancel in the gradient, before squaring: float32
    keeps the small remainder where the footprint is thousands of periods wide)."""
    cov = 0.0
    for t, s, w, sign, re, im in beat.pairs:
        ct, st, gt, at = tc[t]
        cs, ss, gs, as_ = ts[w][s]
        cos_a = ct * cs - sign * st * ss          # cos(theta +- psi)
        sin_a = st * cs + sign * ct * ss
        v_joint = sum((a + sign * b) ** 2 for a, b in zip(gt, gs))
        cov = cov + (re * cos_a - im * sin_a) * (dr.exp(-0.5 * v_joint) - at * as_)
    return cov


def _dot(a, b):
    """a . b of two affine gradients (None: zero)."""
    if a is None or b is None:
        return 0.0
    return sum(x * y for x, y in zip(a, b))


def with_beat(ctx, group: tuple, root: int, phases: dict, stein):
    """Cov(c, a - b) of select ``root``: the beat series where every shared input's sd reaches
    :data:`SWITCH`, ``stein`` elsewhere. ``group``: (root, c, a, b, BeatPairs) of the selects
    with this condition (a colour's channels), whose series run in one per-packet branch (the
    terms' angles and attenuations once for all; narrow packets skip it); ``phases``: region
    root -> (jf, rotations of X, rotations of Y, grad X, grad Y), kept by
    :class:`.jacobi.JacobiFamily`."""
    done = ctx.shared("beat_covariances")
    if root not in done:
        members = [m for m in group if all(r in phases for r in m[1:4])]
        if not members:
            return stein
        wide = None
        for name in members[0][4].inputs:
            here = _dot(ctx.row(name), ctx.row(name)) >= SWITCH * SWITCH
            wide = here if wide is None else wide & here
        if not dr.is_array_v(wide):         # an exact shared input: no spread, Stein's form
            return stein

        like = [x for x in (stein, wide) if dr.is_array_v(x)]

        def series():
            # the condition's terms once for the members (one condition), before the branch
            tc = _terms(phases[members[0][1]], {p[0] for m in members for p in m[4].pairs})

            def direct():
                out = []
                for _, c, a, b, beat in members:
                    ts = [_terms(phases[r], {p[1] for p in beat.pairs if p[2] == w}) for w, r in enumerate((a, b))]
                    out.append(beat_covariance(beat, tc, ts))
                return tuple(out)
            if not RECURRENT:
                return direct()
            runs = select_beat_runs.runs(members, phases)
            starts = select_beat_runs.starts(runs, phases, {t: v[2] for t, v in tc.items()})
            return choose(select_beat_runs.in_range(starts), lambda: select_beat_runs.covariances(
                runs, starts, len(members), phases, tc), direct, like=like)
        # the narrow side first: choose counts a NaN lane (off the surface) as its first side
        covs = choose(~wide, lambda: (0.0 * stein,) * len(members), series, like=like)
        for m, cov in zip(members, covs):
            done[m[0]] = (wide, cov)
        if root not in done:
            return stein
    wide, cov = done[root]
    return dr.select(wide, cov, stein)
