"""What every rule module shares: the rule signature, its wrappers, and how a rule covers kernels.

A *rule* is ``rule(kernel, args: list[RV], cov, params) -> (mean, var)``: ``args`` are the
operands as :class:`~mi_bandlimit.rv.RV` (mean, var), ``cov`` the covariance of the first two
operands (from the node's rho rule), ``params`` the node's static parameters, ``kernel`` a
:class:`~mi_bandlimit.kernels.Kernel`. Rules only run where some operand varies; the engine
returns the plain op where sigma is 0, limits sigma near singularities (Yang & Barnes 2018,
sec. 4.4) and keeps results finite and within the op's range.

A table entry says which kernels a rule serves, as a mapping kernel name -> rule, evaluated
against :data:`mi_bandlimit.kernels.KERNELS` when it is read (so a kernel registered later is
served too):

- :func:`every_kernel` (rule): one rule written against the kernel's methods, for every kernel;
- :func:`by_form` (gaussian=..., antiderivative=...): the rule exists per *exact form* of a
  kernel (``Kernel.exact_form``); a kernel whose form is not listed has no rule, and
  :func:`mi_bandlimit.missing_rules` lists it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Callable, Iterator

import drjit as dr

from ..kernels import KERNELS, Kernel
from ..rv import std

Rule = Callable



def var_from_square(mean, square):
    """(mean, E[f^2] - mean^2 clamped at 0); an overflowed E[f^2] stays +inf (the engine
    saturates it at 1e18) instead of turning into inf - inf = NaN and then 0."""
    return mean, dr.select(dr.isinf(square), square, dr.maximum(square - mean * mean, 0.0))


def unary(mean_square: Callable) -> Rule:
    """Wrap ``(kernel, mu, var, params) -> (mean, square)`` as a rule."""
    def rule(k: Kernel, args, cov, params):
        x = args[0]
        return var_from_square(*mean_square(k, x.mean, x.var, params))
    rule.__doc__ = mean_square.__doc__
    return rule


def unary_mv(mean_var: Callable) -> Rule:
    """Wrap ``(kernel, mu, var, params) -> (mean, var)`` as a rule."""
    def rule(k: Kernel, args, cov, params):
        return mean_var(k, args[0].mean, args[0].var, params)
    rule.__doc__ = mean_var.__doc__
    return rule


class _ByForm(Mapping):
    """kernel name -> rule, for the registered kernels whose ``exact_form`` has a rule."""

    def __init__(self, forms: dict[str, Rule]) -> None:
        self.forms = dict(forms)

    def __getitem__(self, name: str) -> Rule:
        k = KERNELS.get(name)
        if k is None or k.exact_form not in self.forms:
            raise KeyError(name)
        return self.forms[k.exact_form]

    def __iter__(self) -> Iterator[str]:
        return (n for n, k in KERNELS.items() if k.exact_form in self.forms)

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def __eq__(self, other) -> bool:
        return isinstance(other, _ByForm) and other.forms == self.forms

    __hash__ = None

    def __repr__(self) -> str:
        return f"by_form({', '.join(self.forms)})"


class _EveryKernel(_ByForm):
    """One rule for every registered kernel."""

    def __init__(self, rule: Rule) -> None:
        super().__init__({})
        self.rule = rule

    def __getitem__(self, name: str) -> Rule:
        if name not in KERNELS:
            raise KeyError(name)
        return self.rule

    def __iter__(self) -> Iterator[str]:
        return iter(list(KERNELS))

    def __eq__(self, other) -> bool:
        return isinstance(other, _EveryKernel) and other.rule is self.rule

    __hash__ = None

    def __repr__(self) -> str:
        return f"every_kernel({getattr(self.rule, '__name__', self.rule)!r})"


def every_kernel(rule: Rule) -> Mapping:
    """A table entry: ``rule`` for every kernel (it uses only the kernel's methods)."""
    return _EveryKernel(rule)


def by_form(**forms: Rule) -> Mapping:
    """A table entry with one rule per kernel exact form ('gaussian', 'antiderivative')."""
    return _ByForm(forms)


def is_kernel_generic(rules) -> bool:
    """Whether ``rules`` is an :func:`every_kernel` / :func:`by_form` entry (kept as given)."""
    return isinstance(rules, _ByForm)
