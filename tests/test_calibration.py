"""The 'sampled' rho rule (supplement eq. 14): calibration in the core and from a scene."""

import json
import os

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
mi.set_variant("llvm_ad_rgb")
import drjit as dr  # noqa: E402

import mi_bandlimit as mb  # noqa: E402
from mi_bandlimit import ops as o  # noqa: E402
from mi_bandlimit.plugins.bandlimited import calibrate_scene  # noqa: E402

Float = mi.Float
SCENES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes")


@pytest.mark.parametrize("corr", [-0.6, 0.0, 0.8])
def test_calibrated_rho_of_two_scaled_inputs_is_their_correlation(corr):
    """a = 2u, b = -3v of inputs with correlation corr: rho(a, b) = -corr."""
    n = 2000
    su, sv = 0.3, 0.5
    factor = [[Float(np.full(n, su)), Float(np.zeros(n))],
              [Float(np.full(n, sv * corr)), Float(np.full(n, sv * np.sqrt(1 - corr ** 2)))]]
    means = [Float(np.linspace(0, 1, n)), Float(np.linspace(1, 2, n))]
    g = mb.smooth(lambda u, v: (2.0 * u) + (-3.0 * v), rule="gaussian", rho="sampled")
    assert g.needs_calibration()
    rho = g.calibrate_flat(means, factor, samples=32)
    add = next(c.id for c in g.program.approximable() if c.op == "add")
    assert rho[add] == pytest.approx(-corr, abs=0.02)
    assert all(v == 0.0 for k, v in rho.items() if k != add)      # x * constant: an exact operand
    assert not g.needs_calibration()
    # with the calibrated constant the variance of a + b is the exact one
    _, var = g.evaluate(means, factor)[0]
    want = 4 * su ** 2 + 9 * sv ** 2 - 2 * 6 * corr * su * sv
    np.testing.assert_allclose(np.array(var), want, rtol=0.03)


def test_uncalibrated_sampled_rule_says_what_to_do():
    g = mb.smooth(lambda u, v: (2.0 * u) * (3.0 * v), rho="sampled")
    with pytest.raises(RuntimeError, match="calibrate"):
        g(Float(0.5), Float(0.5), sigma=(0.1, 0.1))


def test_scene_calibration_renders_and_round_trips(tmp_path):
    path = tmp_path / "sampled.json"
    path.write_text(json.dumps({"default": {"rule": "gaussian", "rho": "sampled", "samples": 8}}))
    kw = dict(shader="checkerboard", width="48", height="32")
    scene = mi.load_file(os.path.join(SCENES, "plane.xml"), rule=str(path), **kw)
    other = mi.load_file(os.path.join(SCENES, "plane.xml"), rule=str(path), **kw)
    done = calibrate_scene(scene, points=1024)
    assert len(done) == 1 and all(np.isfinite(v) and -1 <= v <= 1 for r in done.values() for v in r.values())
    img = np.array(mi.render(scene, spp=1))
    assert np.all(np.isfinite(img))
    # only the scene's own texture was calibrated: the other scene's still needs it
    assert calibrate_scene(other, points=256)
    # the calibrated values go into a choice file, which renders without calibration
    from mi_bandlimit.plugins.bandlimited import _INSTANCES
    tex = next(t for t in _INSTANCES if id(t.sigma_pixel) in {id(v) for _, v in mi.traverse(scene).items()})
    saved = tmp_path / "calibrated.json"
    tex.program.save(saved)
    again = mi.load_file(os.path.join(SCENES, "plane.xml"), rule=str(saved), **kw)
    np.testing.assert_allclose(np.array(mi.render(again, spp=1)), img, atol=1e-6)
    dr.sync_thread()
