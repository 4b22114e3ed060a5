"""mi_bandlimit: antialiasing procedural shaders by approximate program smoothing.

Yang & Barnes, "Approximate Program Smoothing Using Mean-Variance Statistics,
with Application to Procedural Shader Bandlimiting", Eurographics 2018.

    import mi_bandlimit as mb
    from mi_bandlimit import ops as o
    g = mb.smooth(lambda u, v: o.step(0.5, o.fract(u)), rule="gaussian")
    mean = g(u, v, sigma=(su, sv))
"""

import os as _os

from . import _llvm


def _source_checkout_layout() -> None:
    """Run from a source checkout (``PYTHONPATH=.`` or the current folder), the top-level
    folders ``plugins/``, ``tuning/`` and ``scenes/`` are the subpackages ``mi_bandlimit.plugins``,
    ``.tuning`` and ``.scenes``, as pyproject.toml's package-dir maps them in an install."""
    here = _os.path.dirname(_os.path.abspath(__file__))
    root = _os.path.dirname(here)
    if (not _os.path.isdir(_os.path.join(here, "plugins"))
            and _os.path.isfile(_os.path.join(root, "plugins", "__init__.py"))
            and _os.path.isfile(_os.path.join(root, "pyproject.toml"))):
        __path__.append(root)


_source_checkout_layout()

_llvm.provision()          # must run before drjit is imported anywhere
import drjit as _dr        # noqa: E402

_llvm.check_loaded()

from . import ops, primitives  # noqa: E402
from .ir import Program, TraceError, trace  # noqa: E402
from .smooth import Choice, SmoothedProgram, smooth  # noqa: E402
from .families import RHOS, MC_SAMPLES, choices_for, missing_rules, register_op, rule_names  # noqa: E402

__all__ = ["ops", "primitives", "trace", "Program", "TraceError", "smooth", "SmoothedProgram",
           "Choice", "RULES", "ALL_RULES", "RHOS", "MC_SAMPLES", "choices_for", "missing_rules", "register_op"]

__version__ = "0.1.0"


def __getattr__(name: str):
    # the rule names are read from the family registry when asked for (a kernel added later counts)
    if name == "RULES":
        return rule_names()
    if name == "ALL_RULES":
        return rule_names(tunable_only=False)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register_plugins() -> None:
    """Register the Mitsuba plugins for the active variant (if Mitsuba has one set)."""
    from .plugins import register
    register()


_register_plugins()
