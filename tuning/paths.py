"""Where the tuner and the experiments read and write by default.

From a source checkout (the folder above this package holds ``pyproject.toml`` and
``tuning/``) results go to the checkout's ``results/`` and documents to its ``docs/``; from
an installed package, to ``results/`` and ``docs/`` under the current folder. The bundled
scenes always come from :mod:`mi_bandlimit.scenes`.
"""

from __future__ import annotations

from pathlib import Path

_ABOVE = Path(__file__).resolve().parent.parent


def _root() -> Path:
    if (_ABOVE / "pyproject.toml").is_file() and (_ABOVE / "tuning").is_dir():
        return _ABOVE
    return Path.cwd()


#: the checkout (run from one) or the current folder (an installed package)
ROOT = _root()
RESULTS = ROOT / "results"
DOCS = ROOT / "docs"


def shown(path: Path) -> str:
    """A path as the reader should type it: relative to :data:`ROOT`, else absolute."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(ROOT.resolve()))
    except ValueError:
        return str(p)


#: how the documents written by the tuner and the experiments tell the reader to run them
#: (works from a checkout with the repository on PYTHONPATH and from an install; the console
#: script ``mi-bandlimit-tune`` is the same command)
COMMAND = "python -m mi_bandlimit.tuning"
