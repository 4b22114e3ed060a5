"""The tuner's JSON checkpoint: written atomically after every finished generation.

Layout (``checkpoint.json`` in the output folder, or ``checkpoint.json.gz``, the same JSON
gzipped, where the folder is kept under version control)::

    {"format": "mi_bandlimit-tuning-checkpoint", "version": 1,
     "config": {...},          # what was tuned: shader, geometry, parallax, size, seed, genome layout
     "search": {"records": [...], "populations": [[record index, ...], ...], "elapsed_s": s},
     "baselines": {...}}       # plain, dorn, gaussian, box, supersampling results

``config`` identifies the tuning problem; a folder holding another problem's checkpoint is
refused with the keys that differ (:class:`CheckpointMismatch`). Settings that only say how
long to search (generations, minutes) are not part of it, so a finished run can be extended.
"""

from __future__ import annotations

import gzip
import json
import math
import os
from pathlib import Path
from typing import Any

FORMAT = "mi_bandlimit-tuning-checkpoint"
VERSION = 1
NAME = "checkpoint.json"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (unreadable, another format, another problem)."""


class CheckpointMismatch(CheckpointError):
    """The output folder holds the checkpoint of another tuning configuration."""


def _clean(x: Any) -> Any:
    """JSON cannot hold inf/nan: they become None."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write_json(path: Path, data: Any, compress: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically (temp file + os.replace): a kill never leaves
    a half-written file. ``compress``: write ``path.gz`` instead (gzip of compact JSON, for
    results kept under version control) and remove a plain ``path`` left from before; returns
    the path written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    target = path.with_name(path.name + ".gz") if compress else path
    tmp = target.with_name(target.name + ".tmp")
    if compress:
        text = json.dumps(_clean(data), separators=(",", ":"), allow_nan=False)
        with open(tmp, "wb") as f:
            f.write(gzip.compress(text.encode(), compresslevel=9, mtime=0))
            f.flush()
            os.fsync(f.fileno())
    else:
        with open(tmp, "w") as f:
            json.dump(_clean(data), f, indent=1, allow_nan=False)
            f.flush()
            os.fsync(f.fileno())
    os.replace(tmp, target)
    stale = path if compress else path.with_name(path.name + ".gz")
    if stale.exists():
        stale.unlink()
    return target


def json_path(path: Path) -> Path | None:
    """``path`` or its compressed ``path.gz`` (:func:`write_json`), whichever exists (None if
    neither)."""
    path = Path(path)
    for p in (path, path.with_name(path.name + ".gz")):
        if p.exists():
            return p
    return None


def read_json(path: Path) -> Any:
    """The JSON at ``path`` or at its compressed ``path.gz``; FileNotFoundError if neither."""
    found = json_path(path)
    if found is None:
        raise FileNotFoundError(f"{path} (nor {Path(path).name}.gz) does not exist")
    raw = found.read_bytes()
    return json.loads(gzip.decompress(raw) if found.suffix == ".gz" else raw)


def save(folder: Path, config: dict, search_state: dict, baselines: dict | None = None,
         compress: bool = False) -> Path:
    """Write ``folder/checkpoint.json`` (``compress``: ``checkpoint.json.gz``); returns its path."""
    return write_json(Path(folder) / NAME, {"format": FORMAT, "version": VERSION, "config": config,
                                             "search": search_state, "baselines": baselines or {}},
                      compress=compress)


def load(folder: Path) -> dict | None:
    """The checkpoint in ``folder`` (``checkpoint.json`` or ``checkpoint.json.gz``), or None if
    there is none."""
    path = json_path(Path(folder) / NAME)
    if path is None:
        return None
    try:
        data = read_json(Path(folder) / NAME)
    except (OSError, ValueError) as e:
        raise CheckpointError(f"{path} is not a readable checkpoint ({e}); move it away to start over") from e
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a tuning checkpoint (format {data.get('format') if isinstance(data, dict) else None!r})")
    if data.get("version") != VERSION:
        raise CheckpointError(f"{path} has checkpoint version {data.get('version')}, this tuner reads {VERSION}")
    return data


def check_config(saved: dict, current: dict, folder: Path) -> None:
    """Raise :class:`CheckpointMismatch` naming every key where the two configs differ."""
    saved_c, cur_c = _clean(saved), _clean(current)
    keys = sorted(set(saved_c) | set(cur_c))
    diff = [k for k in keys if saved_c.get(k) != cur_c.get(k)]
    if diff:
        parts = []
        for k in diff:
            a, b = saved_c.get(k), cur_c.get(k)
            if isinstance(a, (list, dict)) or isinstance(b, (list, dict)):
                parts.append(f"{k} (differs)")
            else:
                parts.append(f"{k}: checkpoint {a!r}, requested {b!r}")
        raise CheckpointMismatch(
            f"{folder} holds the checkpoint of another tuning configuration ({'; '.join(parts)}). "
            "Choose another --out folder, or remove that folder to start over.")
