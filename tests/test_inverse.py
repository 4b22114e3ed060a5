"""Inverse rendering end to end (mi_bandlimit.inverse): Adam through mi.render + dr.backward
recovers a stripe texture's frequency and phase from a supersampled render of the plain
shader, where the plain shader's own gradient is zero."""

from __future__ import annotations

import math

import pytest

mi = pytest.importorskip("mitsuba")
mi.set_variant("llvm_ad_rgb")
from mi_bandlimit import inverse as I  # noqa: E402

START = 0.18      # periods off


@pytest.fixture(scope="module")
def ref():
    return I.target(64, 48, spp=64)


def test_start_is_off_by_the_requested_offset():
    err = I.errors(I.start_point(START))
    assert err["phase"] == pytest.approx(START)
    assert err["freq"] == pytest.approx(START / I.TRUE["freq"])


@pytest.mark.parametrize("variant", ["smoothed", "annealed"])
def test_smoothed_fit_recovers_frequency_and_phase(ref, variant):
    h = I.fit_variant(variant, I.start_point(START), ref, steps=100)
    final = I.errors(h.values[-1])
    assert final["freq"] < I.TOLERANCE and final["phase"] < I.TOLERANCE, (variant, h.values[-1])
    assert h.loss[-1] < 0.2 * h.loss[0]


def test_plain_shader_gradient_is_zero_so_nothing_moves(ref):
    start = I.start_point(START)
    h = I.fit_variant("plain", start, ref, steps=5)
    assert h.values[-1] == pytest.approx(start, rel=1e-6)
    assert not h.converged


def test_anneal_schedule_goes_from_wide_to_the_footprint():
    s = I.anneal_schedule(10, 3.0, 0.5, 0.5)
    assert s[0] == pytest.approx(3.0) and s[-1] == pytest.approx(0.5)
    assert all(a >= b for a, b in zip(s, s[1:]))


def test_bad_variant_and_schedule_are_clear_errors(ref):
    with pytest.raises(ValueError, match="unknown variant 'sharp'; allowed: plain, smoothed"):
        I.fit_variant("sharp", I.TRUE, ref)
    with pytest.raises(ValueError, match="sigma schedule has 3 entries for 5 steps"):
        I.fit(I.TRUE, ref, steps=5, sigma=[1.0, 0.7, 0.5])


def test_backward_cost_measures_both_passes():
    c = I.backward_cost(32, 24, repeats=2)
    assert c["render_s"] > 0 and c["render_backward_s"] > 0
    assert math.isfinite(c["ratio"]) and c["ratio"] == pytest.approx(c["render_backward_s"] / c["render_s"])
    # the backward pass launches the forward's work again plus the adjoint kernels
    assert c["render_backward_kernels"] > c["render_kernels"] >= 1
    assert c["render_backward_ops"] > c["render_ops"] > 0
