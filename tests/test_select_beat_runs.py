"""The beat series' pairs by recurrences (periodic/select_beat_runs.py): equal to the direct form
(one exponential per pair, select_beat.beat_covariance) where its range condition holds, in
float64 and float32; wrong where it does not; fire's colour unchanged through the smoothing core."""

from __future__ import annotations

import drjit as dr
import numpy as np
import pytest
from drjit.llvm.ad import Float, Float64

import mi_bandlimit as mb
from mi_bandlimit.periodic import jacobi, select_beat, select_beat_runs as runs_mod
from test_jacobi_select import _fire_colour


def _setup(F, su, sv, mu, mv):
    """Fire colour's beat group and per-lane phase data: the condition's and branches' phases
    (u, v as the factor's two columns: grad u = (su, 0), grad v = (0, sv))."""
    sp = mb.smooth(_fire_colour)
    members = next(r.data.beat for r in sp.plan.regions.values() if getattr(r.data, "beat", None))
    fits = {r.root: r.data[0] for r in sp.plan.regions.values()
            if isinstance(r.data, tuple) and isinstance(r.data[0], jacobi.JacobiFit)}
    mu, mv, su, sv = (F(np.asarray(x, np.float64)) for x in (mu, mv, su, sv))
    zero = F(np.zeros(len(mu)))
    u, v = (su, zero), (zero, sv)
    phases = {}
    for root in {x for m in members for x in m[1:4]}:
        jf = fits[root]
        ph = jf.phase
        (iu, wu), = ph.xs
        y_is_v = ph.g == 1.0                  # the condition: x = u / 2 pi + b sin(v + 55)
        mx = wu * (mu if y_is_v else mv)
        gx = [wu * g for g in (u if y_is_v else v)]
        my = mv if y_is_v else mu * mu       # the palettes: Y = u^2, grad 2 mu grad u
        gy = list(v) if y_is_v else [2.0 * mu * g for g in u]
        tx, ty = jacobi._rotations(jacobi.TWO_PI * (ph.c + mx), jf.kmax), jacobi._rotations(ph.g * my + ph.d, jf.nmax)
        phases[root] = (jf, tx, ty, gx, gy)
    return members, phases


def _both(F, su, sv, mu, mv):
    """(recurrence, direct, in_range) per member, as float64 NumPy arrays."""
    members, phases = _setup(F, su, sv, mu, mv)
    tc = select_beat._terms(phases[members[0][1]], {p[0] for m in members for p in m[4].pairs})
    runs = runs_mod.runs(members, phases)
    starts = runs_mod.starts(runs, phases, {t: v[2] for t, v in tc.items()})
    rec = runs_mod.covariances(runs, starts, len(members), phases, tc)
    direct = [select_beat.beat_covariance(beat, tc, [select_beat._terms(phases[r], {p[1] for p in beat.pairs if p[2] == w})
                                                     for w, r in enumerate((a, b))])
              for _, c, a, b, beat in members]
    ok = np.array(runs_mod.in_range(starts), bool)
    return [np.array(x, np.float64) for x in rec], [np.array(x, np.float64) for x in direct], ok


def _lanes(n=3000, seed=0, su=(0.02, 0.8), sv=(0.4, 60.0)):
    rng = np.random.default_rng(seed)
    return (np.exp(rng.uniform(*np.log(su), n)), np.exp(rng.uniform(*np.log(sv), n)),
            rng.uniform(50, 150, n), rng.uniform(0, 6, n))


@pytest.mark.parametrize("F", [Float64, Float])
def test_recurrence_equals_one_exponential_per_pair_in_range(F):
    """Footprints narrow along u (sd 0.02-0.8), 0.4-60 wide along v: the range condition holds on
    nearly all lanes, and there the covariances match the direct form's (float64: 1e-9; float32:
    3e-5, the rounding of the exponents taken along runs of up to 16 steps, against covariances
    of order 0.1)."""
    rec, direct, ok = _both(F, *_lanes())
    assert ok.mean() > 0.95
    tol = 1e-9 if F is Float64 else 3e-5
    for x, y in zip(rec, direct):
        assert np.max(np.abs(x - y)[ok]) <= tol
        assert np.max(np.abs(y)) > 0.02                 # the pairs do contribute here


def test_out_of_range_the_recurrence_loses_the_ridge():
    """Wide along u too (sd(u) 2-4): along a run the pair's variance has its least value inside
    while its start underflows (the condition's k against the palettes' l 0.01 u), so the
    recurrence starts from zero and misses the pair's ridge; :func:`in_range` is false there."""
    rec, direct, ok = _both(Float64, *_lanes(400, seed=1, su=(2.0, 4.0), sv=(1.0, 5.0)))
    assert ok.mean() < 0.5
    worst = max(np.max(np.abs(x - y)[~ok]) for x, y in zip(rec, direct))
    assert worst > 1e-3


def test_fire_colour_unchanged_by_the_recurrence(monkeypatch):
    """Through the smoothing core (select_beat.RECURRENT on, against in_range forced off: the
    direct form everywhere) at footprints wide along v, narrow and wide along u (both forms
    within a packet)."""
    monkeypatch.setattr(select_beat, "RECURRENT", True)
    rng = np.random.default_rng(3)
    n = 300
    cases = [(0.05, 2.0), (0.3, 10.0), (1.0, 1.0), (3.0, 3.0)]
    # the cases side by side in one evaluation (each its own run of 16-lane packets): one trace
    mu, mv = rng.uniform(50, 150, n * len(cases)), rng.uniform(0, 6, n * len(cases))
    su, sv = (np.repeat([c[k] for c in cases], n) for k in (0, 1))
    z = np.zeros_like(mu)
    sp = mb.smooth(_fire_colour)

    def colour():
        out = sp.evaluate([Float(mu), Float(mv)], [[Float(su), Float(z)], [Float(z), Float(sv)]])
        return np.stack([np.asarray(c[0], float) for c in out], 1)
    now = colour()
    monkeypatch.setattr(runs_mod, "in_range", lambda starts: False)
    err = np.abs(now - colour()).max(axis=1)
    for k, c in enumerate(cases):
        assert np.max(err[k * n:(k + 1) * n]) <= 2e-6, c
