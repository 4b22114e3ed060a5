"""mi_bandlimit: antialiasing procedural shaders by approximate program smoothing.

Yang & Barnes, "Approximate Program Smoothing Using Mean-Variance Statistics,
with Application to Procedural Shader Bandlimiting", Eurographics 2018.

    import mi_bandlimit as mb
    from mi_bandlimit import ops as o
    g = mb.smooth(lambda u, v: o.step(0.5, o.fract(u)), rule="gaussian")
    mean = g(u, v, sigma=(su, sv))
"""

from . import _llvm

_llvm.provision()          # must run before drjit is imported anywhere
import drjit as _dr        # noqa: E402

_llvm.check_loaded()

from . import ops, primitives  # noqa: E402
from .ir import Program, TraceError, trace  # noqa: E402
from .smooth import Choice, SmoothedProgram, smooth  # noqa: E402
from .rules import RULES, RHOS, MC_SAMPLES, choices_for, missing_rules, register_op  # noqa: E402

__all__ = ["ops", "primitives", "trace", "Program", "TraceError", "smooth", "SmoothedProgram",
           "Choice", "RULES", "RHOS", "MC_SAMPLES", "choices_for", "missing_rules", "register_op"]

__version__ = "0.1.0"


def _register_plugins() -> None:
    """Register the Mitsuba plugins for the active variant (if Mitsuba has one set)."""
    try:
        from .plugins import register
    except ImportError:
        return
    register()


_register_plugins()
