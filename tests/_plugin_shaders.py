"""Shaders for the plugin / scene / CLI tests (named in scenes as ``_plugin_shaders:<name>``).

They only use ``mi_bandlimit.ops``, so the tests do not depend on the shader library.
"""

from mi_bandlimit import ops as o

# sinusoid of wave vector K in uv (period ~12 uv units along a rotated direction)
K = (0.31, 0.43)


def stripes(u, v):
    """Hard stripes of period 20 in u: aliased, smoothable."""
    return o.step(0.5, o.fract(u * 0.05))


def wave(u, v):
    """0.5 + 0.5 sin(K . uv): exactly smoothable, E = 0.5 + 0.5 sin(K.mu) exp(-K^T Sigma K / 2)."""
    return 0.5 + 0.5 * o.sin(K[0] * u + K[1] * v)


def bands(u, v, t, freq=0.05, offset=0.0):
    """Stripes moving with t; ``freq`` and ``offset`` are uniforms (texture properties)."""
    return o.step(0.5, o.fract(u * freq + t + offset))


def tinted(u, v, tint=(1.0, 0.5, 0.25)):
    """A colour shader with a 3-vector uniform."""
    s = o.step(0.5, o.fract(u * 0.05))
    return o.vec3(s * tint[0], s * tint[1], s * tint[2])


def lit(u, v, n, view, light):
    """Stripes times a Lambert term and a Phong highlight: reads n, view and light."""
    ln = o.max(o.dot(light, n), 0.0)
    r = o.reflect(-light, n)
    spec = o.pow(o.max(o.dot(r, view), 0.0), 8.0)
    s = o.step(0.5, o.fract(u * 0.05))
    return o.vec3(ln * s + spec, ln * 0.5 + spec, ln * (1.0 - s) + spec)


def everything(u, v, p, n, view, light, t, dpdu, dpdv):
    """Reads every feature (for plumbing tests)."""
    return (0.1 * o.fract(u * 0.1 + v * 0.05 + t) + 0.1 * o.fract(p[0] * 0.01)
            + 0.2 * o.abs(o.dot(n, view)) + 0.2 * o.abs(o.dot(light, n))
            + 0.1 * o.length(dpdu) / (1.0 + o.length(dpdv)))


def uv_scaled(u, v):
    """stripes(2u + 3, 3v - 1): what to_uv = translate(3, -1) scale(2, 3) must give."""
    return stripes(2.0 * u + 3.0, 3.0 * v - 1.0)


def bad_feature(u, w):
    """Asks for a feature the texture cannot supply."""
    return u + w


def branchy(u, v):
    """Branches on a traced value: cannot be traced."""
    if u > 0.5:
        return u
    return v


def cli_echo(argv):
    """A dummy subcommand for the CLI table test."""
    print("echo", " ".join(argv))
    return 3


def two_waves(u, v):
    """A sum of sinusoids of u and of v: the Gaussian rule smooths it exactly."""
    return 0.5 + 0.25 * o.sin(0.37 * u) + 0.25 * o.cos(0.29 * v + 1.0)


def checker(u, v):
    """An xor of two stripe patterns: steps the Gaussian rule does not smooth exactly."""
    a = o.step(0.5, o.fract(u * 0.05))
    b = o.step(0.5, o.fract(v * 0.05))
    return a + b - 2.0 * a * b
