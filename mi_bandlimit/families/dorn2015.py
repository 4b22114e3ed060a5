"""Rule ``dorn2015``: Dorn et al. 2015's rules as published, a baseline to compare with.

Dorn, Barnes, Yang, Weimer 2015, "Automatic shader bandlimiting": each op
that has a *band-limited primitive* (:data:`BANDLIMITED`: the op convolved
with a Gaussian of the std-dev that reaches its input) is replaced by it;
every other op is applied to its operands' (band-limited) means as it is.
The std-devs are propagated by the rule of :data:`mi_bandlimit.families.dorn.DORN_STD`
(std-devs add for + and -, scale with the other operand for * and /, other
ops pass on their child's or the mean of their children's). Yang & Barnes
2018 compare their method against this.

Unlike ``dorn`` (whose means are this project's exact Gaussian rules), no
rewrite beyond the paper is used: the traced ``fract_step`` (a step of an
affine fract, smoothed here as one exact square wave) becomes Dorn's
band-limited step of the band-limited fract, step(f~ - c) with
f~ = E[fract(x)] and the std-dev of x, as their system computes it; ops
with a singularity get no sigma limit (sec. 4.4 is Yang & Barnes's).

======== ===============================================================
op       band-limited mean for X ~ N(mu, s^2)
======== ===============================================================
sin, cos exp(-s^2/2) sin(mu), exp(-s^2/2) cos(mu)
fract    E[fract X] (Gaussian-convolved saw tooth); floor: mu - E[fract X]
abs      E|X| = mu erf(mu / (s sqrt2)) + s sqrt(2/pi) exp(-mu^2 / (2 s^2))
heaviside P(X > 0) = Phi(mu / s); sign: 2 Phi(mu / s) - 1
pow 2    mu^2 + s^2 (their sqr)
select   the band-limited condition c~ mixes the branches: c~ a + (1 - c~) b
======== ===============================================================
"""

from __future__ import annotations

from ..kernels import KERNELS
from ..rules import kernel_rule
from ..rv import RV
from .base import Family, Site
from .dorn import dorn_var

# ops with a Gaussian band-limited primitive in Dorn et al. 2015 (pow: exponent 2 only)
BANDLIMITED = frozenset({"sin", "cos", "fract", "floor", "abs", "heaviside", "sign", "select"})


def _gaussian_mean(op: str, args: list[RV], params: tuple = ()):
    return kernel_rule(op, "gaussian")(KERNELS["gaussian"], args, 0.0, params)[0]


class Dorn2015Family(Family):
    """Band-limited primitives where Dorn et al. 2015 have one, the plain op elsewhere."""

    name = "dorn2015"
    order = 4.0
    tunable = True         # a baseline for the charts and a gene of the tuner
    var_exact_at_zero = True

    def plain_mean(self, op: str, params: tuple) -> bool:
        return not (op in BANDLIMITED or op == "fract_step" or (op == "pow" and params == (2.0,)))

    def has_rule(self, op: str) -> bool:
        from .. import primitives as P
        return op in P.PRIMITIVES

    def node(self, site: Site):
        op, args, params = site.node.op, site.args, site.node.params
        if self.plain_mean(op, params):
            mean = site.plain
        elif op == "fract_step":
            c, above = params
            (x,) = args
            blf = _gaussian_mean("fract", [x])
            step = _gaussian_mean("heaviside", [RV(blf - c, x.var)])
            mean = step if above else 1.0 - step
        else:
            mean = _gaussian_mean(op, args, params)
        return mean, dorn_var(site) if site.need_var else None
