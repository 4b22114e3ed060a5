"""The smoothing table: op -> which rule smooths it under which kernel.

``TABLE[op]`` maps kernel names to rules (:mod:`.base`: ``every_kernel(rule)`` for one
kernel-generic rule, ``by_form(gaussian=..., antiderivative=...)`` where the maths differs per
kernel form; ``register_op`` may add a plain dict for a user op). The rules live in modules
split by mathematics:

============================ ================================================================
:mod:`.quadrature`           kernel quadrature (tan, asin, acos, log, sqrt; the fallbacks)
:mod:`.piecewise`            partial moments: heaviside, sign, abs, clamp, smoothstep, min/max c
:mod:`.periodic`             fract, floor, the square wave fract_step
:mod:`.powers`               integer and real powers
:mod:`.transcendental`       sin, cos, exp, sinh, cosh, tanh, atan
:mod:`.binary`               add, sub, neg, mul, div, min, max, select, atan2
============================ ================================================================

Formulas are derived in each module (the supplement's Table 3 is damaged; see
docs/ for the derivations the paper does not give).
"""

from __future__ import annotations

from collections.abc import Mapping

from . import binary as B
from . import periodic as PER
from . import piecewise as PW
from . import powers as POW
from . import transcendental as T
from .base import by_form, every_kernel
from .quadrature import quadrature

TABLE: dict[str, Mapping] = {
    "neg": every_kernel(B.NEG),
    "add": every_kernel(B.ADD),
    "sub": every_kernel(B.SUB),
    "mul": every_kernel(B.MUL),
    "div": every_kernel(B.DIV),
    "pow": every_kernel(POW.POW),
    "sin": every_kernel(T.SIN),
    "cos": every_kernel(T.COS),
    "tan": every_kernel(quadrature("tan")),
    "asin": every_kernel(quadrature("asin")),
    "acos": every_kernel(quadrature("acos")),
    "atan": by_form(**T.ATAN),
    "atan2": every_kernel(B.ATAN2),
    "sinh": every_kernel(T.SINH),
    "cosh": every_kernel(T.COSH),
    "tanh": by_form(**T.TANH),
    "exp": every_kernel(T.EXP),
    "log": every_kernel(quadrature("log")),
    "sqrt": every_kernel(quadrature("sqrt")),
    "abs": every_kernel(PW.ABS),
    "sign": every_kernel(PW.SIGN),
    "heaviside": every_kernel(PW.HEAVISIDE),
    "floor": by_form(**PER.FLOOR),
    "fract": every_kernel(PER.FRACT_RULE),
    "clamp": every_kernel(PW.CLAMP),
    "smoothstep": every_kernel(PW.SMOOTHSTEP_RULE),
    "fract_step": every_kernel(PER.FRACT_STEP),
    "min": every_kernel(B.MIN),
    "max": every_kernel(B.MAX),
    "select": every_kernel(B.SELECT),
}

# Rules marked approximate (not exact convolutions); the tests use looser tolerances for them.
APPROXIMATE: dict[str, str] = {
    "tan": "quadrature", "asin": "quadrature", "acos": "quadrature",
    "atan": "erf-mixture fit + quadrature of the remainder (4e-3 mean, 2e-2 square); box and "
            "tent: the mean exact where the half-width is >= 0.3",
    "tanh": "gaussian: erf-mixture fit + quadrature of the remainder (6e-4 mean, 1.4e-3 "
            "square); box and tent: exact where the half-width is >= 0.3, the fit below",
    "log": "quadrature", "sqrt": "quadrature",
    "atan2": "one constant operand: the atan rule (+ E|atan|, C^2 remainder by quadrature); two: quadrature 3x3",
    "div": "quadrature of 1/b, delta-method covariance",
    "pow": "quadrature for negative / fractional exponents",
    "min": "Clark: exact for jointly Gaussian operands only",
    "max": "Clark: exact for jointly Gaussian operands only",
    "select": "assumes the condition independent of the branches",
}
