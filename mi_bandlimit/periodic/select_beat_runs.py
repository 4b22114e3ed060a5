"""The beat series' pairs by recurrences along the branch term's n (two exponentials per run).

A kept pair of :mod:`.select_beat` (term t of the condition, term s = (m, l) of a branch, sign
+-1) contributes Re[coef (Z - Y)], with Y = T_t S_s (T = e^{-Vt / 2} e^{i theta_t}, S likewise,
conj S for sign -1) and

    Z(l) = exp(-|F(l)|^2 / 2 + i (theta_t +- psi_{m,l})),  F(l) = grad theta_t +- (m C + l D)

(C = 2 pi grad X, D = g grad Y of the branch's phase: the angle's affine gradient, so
|F|^2 = Var(theta +- psi)). Along a run (t, sign, m; l = l0, l0 + 1, ...) the exponent is a
quadratic in l, E(l + 1) - E(l) = sign F(l) . D + |D|^2 / 2, hence

    Z(l + 1) = Z(l) W(l),  W(l) = e^{-(sign F(l) . D + |D|^2 / 2) +- i (g mY + d)},
    W(l + 1) = W(l) e^{-|D|^2}

(the angle is linear in l: a rotation by the branch's first Y rotation). Per run two
exponentials (Z(l0), W(l0)), per lane one (e^{-|D|^2}); per pair two complex multiplies where
the direct form takes an exponential. The runs are shared by the selects of one condition whose
branches have one phase (a colour's channels): only the coefficients differ.

Float32: E(l) >= 0, convex in l. Where E(l0) <= :data:`CAP` the products are the true values
(none underflows before it should, W(l) <= e^{E(l0)} and decreasing), and E's rounding stays
of order CAP times the epsilon. Where E(l0) > CAP and E's least value on the run is at least
CAP, every Z(l) is negligible, and W(l0)'s exponent is clamped at CAP so that they stay so (no
0 times inf). Elsewhere (a ridge of E inside a run whose start underflows: footprints wide
along both inputs) :func:`in_range` is false and the caller takes the direct form
(:func:`.select_beat.beat_covariance`, one exponential per pair). Used where
:data:`.select_beat.RECURRENT` is set (off: on fire's render it bought no time, docs/fire.md)."""

from __future__ import annotations

import math

import drjit as dr

CAP = 80.0            # largest start exponent (float32: e^-87)
TWO_PI = 2.0 * math.pi


def runs(members: list, phases: dict) -> tuple[dict, dict]:
    """Host grouping of the members' pairs: ({(branch phase, t, sign, m): {l: [(member, re,
    im)]}}, {branch phase: a region of it}), a branch phase keyed by its tables' identity (one
    for a colour's channels)."""
    out: dict = {}
    regions: dict = {}
    for j, (_, c, a, b, beat) in enumerate(members):
        for t, s, w, sign, re, im in beat.pairs:
            r = (a, b)[w]
            pid = _phase_id(phases[r])
            regions.setdefault(pid, r)
            m, l = phases[r][0].terms[s][:2]
            out.setdefault((pid, t, sign, m), {}).setdefault(l, []).append((j, re, im))
    return out, regions


def _phase_id(phase) -> tuple:
    jf, tx, ty, gx, gy = phase
    return (id(tx), id(ty), id(gx), id(gy), jf.phase.g)


def _gradients(phase, n_cols: int) -> tuple[list, list]:
    """C = 2 pi grad X and D = g grad Y of a branch phase (lists over the factor's columns)."""
    jf, _, _, gx, gy = phase
    gx = gx if gx is not None else [0.0] * n_cols
    gy = gy if gy is not None else [0.0] * n_cols
    return [TWO_PI * x for x in gx], [jf.phase.g * y for y in gy]


def starts(runs_: tuple, phases: dict, cond_grad: dict) -> dict:
    """Per run: (E(l0), b = sign F(l0) . D, |D|^2 / 2, l0, L = l1 - l0, E's least value on
    [l0, l1]) on the lanes; the least value from the vector F(l0 + x*) at the quadratic's
    clamped minimum x* (its large parts cancel before squaring, as in the direct form)."""
    slots_of, regions = runs_
    out = {}
    for key, slots in slots_of.items():
        pid, t, sign, m = key
        gt = cond_grad[t]
        C, D = _gradients(phases[regions[pid]], len(gt))
        l0, span = min(slots), max(slots) - min(slots)
        F = [a + sign * (m * c + l0 * d) for a, c, d in zip(gt, C, D)]
        E = 0.5 * sum(x * x for x in F)
        b = sign * sum(x * d for x, d in zip(F, D))
        half_dd = 0.5 * sum(d * d for d in D)
        x = dr.clip(-0.5 * b / dr.maximum(half_dd, 1e-30), 0.0, float(span))
        least = 0.5 * sum((f + (sign * x) * d) ** 2 for f, d in zip(F, D))
        out[key] = (E, b, half_dd, l0, span, least)
    return out


def in_range(starts_: dict):
    """Lanes where every run's recurrence holds (module docstring): E(l0) <= CAP, or E at
    least CAP on the whole run (True: no run)."""
    ok = True
    for E, _, _, _, _, least in starts_.values():
        here = (E <= CAP) | (least >= CAP)
        ok = here if ok is True else ok & here
    return ok


def covariances(runs_: tuple, starts_: dict, n_members: int, phases: dict, tc: dict) -> tuple:
    """Cov(c, a - b) of each member by the runs' recurrences (module docstring). ``tc``: the
    condition's terms by index, (cos, sin, grad, attenuation) of :func:`.select_beat._terms`."""
    slots_of, regions = runs_
    covs = [0.0] * n_members
    steps: dict = {}        # branch phase -> e^{-|D|^2}
    sides: dict = {}        # (branch phase, m, l) -> S = e^{-|m C + l D|^2 / 2} e^{i psi}
    grads: dict = {}        # branch phase -> (C, D)
    own: dict = {}          # t -> T = e^{-Vt / 2} e^{i theta_t}
    for key, slots in slots_of.items():
        pid, t, sign, m = key
        _, tx, ty, _, _ = phases[regions[pid]]
        E, b, half_dd, l0, span, _ = starts_[key]
        ct, st, gt, at = tc[t]
        if t not in own:
            own[t] = (at * ct, at * st)
        Tr, Ti = own[t]
        cp, sp = angle(tx, ty, m, l0)                  # psi_{m, l0}
        sp = sign * sp
        mag = dr.exp(-E)
        zr, zi = mag * (ct * cp - st * sp), mag * (st * cp + ct * sp)
        if span:
            if pid not in steps:
                steps[pid] = dr.exp(-2.0 * half_dd)
            wmag = dr.exp(dr.minimum(-(b + half_dd), CAP))
            c1, s1 = ty[1]
            wr, wi = wmag * c1, wmag * (sign * s1)
        for l in range(l0, l0 + span + 1):
            if l > l0:
                zr, zi = zr * wr - zi * wi, zr * wi + zi * wr
                wr, wi = wr * steps[pid], wi * steps[pid]
            if l not in slots:
                continue
            if (pid, m, l) not in sides:
                if pid not in grads:
                    grads[pid] = _gradients(phases[regions[pid]], len(gt))
                sides[(pid, m, l)] = _side(phases[regions[pid]], *grads[pid], m, l)
            Sr, Si = sides[(pid, m, l)]
            Si = sign * Si
            dzr, dzi = zr - (Tr * Sr - Ti * Si), zi - (Tr * Si + Ti * Sr)
            for j, re, im in slots[l]:
                covs[j] = covs[j] + (re * dzr - im * dzi)
    return tuple(covs)


def _side(phase, C: list, D: list, m: int, l: int) -> tuple:
    """S = e^{-|m C + l D|^2 / 2} (cos psi, sin psi) of a branch term (m, l)."""
    _, tx, ty, _, _ = phase
    att = dr.exp(-0.5 * sum((m * c + l * d) ** 2 for c, d in zip(C, D)))
    cp, sp = angle(tx, ty, m, l)
    return att * cp, att * sp


def angle(tx: list, ty: list, m: int, l: int) -> tuple:
    """(cos, sin) of 2 pi m (mX + c) + l (g mY + d) from the phase's rotation tables."""
    ck, sk = tx[m]
    cn, sn = ty[abs(l)]
    sn = sn if l >= 0 else -sn
    return ck * cn - sk * sn, sk * cn + ck * sn
