"""Rule choices: one per node, from arguments or a choice file.

A choice file is JSON::

    {"shader": name, "fingerprint": hex, "default": choice, "nodes": {node_id: choice}}
    choice := rule name | {"rule": r, "rho": p, "samples": n[, "rho_value": x]}

``fingerprint`` is :meth:`mi_bandlimit.ir.Program.fingerprint` of the program
the file was tuned for (node ids ``n<i>`` are only meaningful for it): loading
a file against a program with another fingerprint is refused; a file without
one (written before fingerprints existed) is accepted with a warning when it
names nodes (one with only a default applies to any program).
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict, dataclass
from typing import Any

from .families import MC_SAMPLES, RHOS, family, rule_names
from .ir import Program

FILE_KEYS = ("default", "nodes", "shader", "parallax", "meta", "fingerprint")


@dataclass(frozen=True)
class Choice:
    """The rule of one node: smoothing rule, correlation rule, Monte Carlo sample count."""

    rule: str = "gaussian"
    rho: str = "zero"
    samples: int = 8

    def validate(self, where: str = "") -> "Choice":
        try:
            f = family(self.rule)
        except ValueError:
            f = None
        if f is None or not f.selectable:
            raise ValueError(f"unknown rule {self.rule!r}{where}; "
                             f"allowed: {', '.join(rule_names(tunable_only=False))}")
        if self.rho not in RHOS:
            raise ValueError(f"unknown rho rule {self.rho!r}{where}; allowed: {', '.join(RHOS)}")
        if not isinstance(self.samples, int) or not 2 <= self.samples <= 32:
            raise ValueError(f"mc sample count {self.samples!r}{where} must be an integer in 2..32 "
                             f"(the tuner uses {MC_SAMPLES})")
        return self

    @staticmethod
    def of(x: Any, base: "Choice | None" = None) -> "Choice":
        base = base or Choice()
        if isinstance(x, Choice):
            return x
        if isinstance(x, str):
            return Choice(x, base.rho, base.samples)
        if isinstance(x, dict):
            unknown = set(x) - {"rule", "rho", "samples", "rho_value"}
            if unknown:
                raise ValueError(f"unknown choice field(s) {sorted(unknown)}; allowed: rule, rho, samples")
            return Choice(x.get("rule", base.rule), x.get("rho", base.rho),
                          int(x.get("samples", base.samples)))
        raise TypeError(f"a rule choice is a rule name, a dict or a Choice, not {type(x).__name__}")


def read_choice_file(choices: Any) -> tuple[dict, str | None]:
    """(choice dict, path or None) of a choice file path or an already-loaded dict."""
    if isinstance(choices, (str, os.PathLike)):
        path = os.fspath(choices)
        if not os.path.exists(path):
            raise FileNotFoundError(f"choice file {path!r} does not exist")
        with open(path) as f:
            try:
                return json.load(f), path
            except json.JSONDecodeError as e:
                raise ValueError(f"choice file {path!r} is not valid JSON: {e}") from None
    if isinstance(choices, dict):
        return choices, None
    raise TypeError(f"choices must be a dict or a JSON file path, not {type(choices).__name__}")


def check_fingerprint(data: dict, program: Program, path: str | None) -> None:
    """Refuse choices tuned for another program; warn where a file carries no fingerprint."""
    where = f"choice file {path!r}" if path else "the choices"
    want = data.get("fingerprint")
    have = program.fingerprint()
    if want is None:
        if path is not None and data.get("nodes"):      # node ids mean something only for one program
            warnings.warn(f"{where} has no program fingerprint (written before fingerprints "
                          f"existed): applying it to shader {program.name!r} unchecked; save it "
                          "again to add one", stacklevel=4)
        return
    if want != have:
        shader = data.get("shader", program.name)
        raise ValueError(f"{where} was tuned for a different program: shader {shader!r} "
                         f"fingerprint {want} vs {have} for {program.name!r} as traced now; "
                         "re-tune it, or delete its 'fingerprint' entry to apply it anyway")


def parse_choices(program: Program, rule: Any, default: str, rho: Any, samples: Any,
                  choices: Any) -> tuple[Choice, dict[str, Choice], dict[str, float]]:
    """(default Choice, {node id: Choice}, {node id: calibrated rho}) of smooth()'s arguments."""
    if isinstance(rule, os.PathLike) or (isinstance(rule, str) and rule.endswith(".json")):
        choices, rule = rule, default
    base = Choice(default if isinstance(rule, dict) else rule,
                  rho if isinstance(rho, str) else "zero",
                  samples if isinstance(samples, int) else 8)
    per_node: dict[str, Choice] = {}
    rho_values: dict[str, float] = {}
    if choices is not None:
        data, path = read_choice_file(choices)
        unknown = set(data) - set(FILE_KEYS)
        if unknown:
            raise ValueError(f"choice file has unknown key(s) {sorted(unknown)}; "
                             "expected 'default' and 'nodes'")
        check_fingerprint(data, program, path)
        base = Choice.of(data.get("default", {}), base)
        for nid, c in data.get("nodes", {}).items():
            per_node[nid] = Choice.of(c, base)
            if isinstance(c, dict) and "rho_value" in c:
                rho_values[nid] = float(c["rho_value"])
    else:
        for name, table in (("rule", rule), ("rho", rho), ("samples", samples)):
            if isinstance(table, dict):
                for nid, val in table.items():
                    c = per_node.get(nid, base)
                    per_node[nid] = Choice(**{**asdict(c), name: val})
    base.validate(" (default)")
    return base, per_node, rho_values
