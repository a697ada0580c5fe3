"""Strict JSON for every file the package writes (RFC 8259): no ``Infinity`` or ``NaN``, the
literals Python's ``json`` writes by default and ``jq``, JavaScript's ``JSON.parse`` and most
other readers refuse.

A metric that may be non-finite is written as ``null`` and read back as what it stands for,
by its key (:data:`NULLS`, the same for every file): a reacquire time never reached is ∞, the
RMS gap error with the leader never in the beam is undefined (NaN). A list under such a key
(an interval, an episode's reacquire times) holds ``null`` for each such element. Any other
non-finite number is refused when written (a ``ValueError`` naming where it is), not turned
into a file other readers reject. Files written before this (with the Python literals) still
read.

Machinery shared by every room, like ``config.py``: it imports none of them.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

NULLS: dict[str, float] = {
    "reacquire_median_s": math.inf,
    "reacquire_p90_s": math.inf,
    "reacquire_median_s_ci": math.inf,
    "reacquire_p90_s_ci": math.inf,
    "reacquire_s": math.inf,  # an episode's losses, the last one perhaps never reacquired
    "in_beam_rms_m": math.nan,  # no step with the leader in the beam
    "in_beam_rms_m_ci": math.nan,
    "rms_gap_m": math.nan,  # its name before evaluation v2 (files written then)
    "rms_gap_m_ci": math.nan,
    "track_err_median_m": math.nan,  # a summary of no episode (a scenario with none trackable)
    "track_err_mean_m": math.nan,
    "track_err_ratio": math.nan,  # paired comparisons (evaluation/paired.py): too few pairs, or a zero median
    "track_err_ratio_ci": math.nan,
    "left_behind_diff_ci": math.nan,
    "lost_diff_ci": math.nan,
    "collision_diff_ci": math.nan,
    "curve": math.nan,  # training's [step, score, RMS gap error] per evaluation
}
"""Keys whose value (or list elements) may be non-finite: what their ``null`` stands for."""


def _stands_for(value: float, means: float) -> bool:
    return value == means or (math.isnan(value) and math.isnan(means))


def _encode(x: Any, key: str | None, where: str) -> Any:
    if isinstance(x, dict):
        return {k: _encode(v, k, f"{where}.{k}" if where else str(k)) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_encode(v, key, f"{where}[{i}]") for i, v in enumerate(x)]
    if isinstance(x, numbers.Real) and not isinstance(x, numbers.Integral) and not math.isfinite(x):
        means = NULLS.get(key) if key is not None else None
        if means is not None and _stands_for(float(x), means):
            return None
        allowed = (f"null there stands for {means}" if means is not None else
                   "no null is defined for it (sonarfollow.common.jsonio.NULLS)")
        raise ValueError(f"{where or 'the value'} is {float(x)}, which strict JSON cannot hold, and {allowed}")
    return x


def _decode(x: Any, key: str | None) -> Any:
    if x is None:
        return NULLS.get(key) if key is not None else None
    if isinstance(x, dict):
        return {k: _decode(v, k) for k, v in x.items()}
    if isinstance(x, list):
        return [_decode(v, key) for v in x]
    return x


def dumps(data: Any, default: Callable[[Any], Any] | None = None) -> str:
    """``data`` as strict JSON text (indented, a final newline): the non-finite values
    :data:`NULLS` allows as ``null``, any other refused. ``default``: as ``json.dumps``'s."""
    return json.dumps(_encode(data, None, ""), indent=2, allow_nan=False, default=default) + "\n"


def loads(text: str) -> Any:
    """JSON text read back, each ``null`` under a key of :data:`NULLS` the value it stands for."""
    return _decode(json.loads(text), None)


def write_json(path: str | Path, data: Any, default: Callable[[Any], Any] | None = None) -> Path:
    """:func:`dumps` into ``path`` atomically (a ``.tmp`` beside it, renamed over it): a reader
    sees the old file or the new one, never half of one."""
    path = Path(path)
    text = dumps(data, default)  # refused before anything is written
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def _writable_folder(folder: Path, what: str) -> None:
    """Refuse unless a file can be created in ``folder`` or, when it does not exist yet, in its
    nearest existing ancestor (tried with a temporary file, removed at once: permissions, a
    read-only file system and root's exemptions all as the real write will meet them)."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise NotADirectoryError(f"{what} cannot be made: a part of its path is a file ({probe})")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise PermissionError(f"{what} cannot be written: {probe} refuses a new file ({exc.strerror or exc})") from None


def check_output_dir(path: str | Path, what: str = "--out") -> Path:
    """Check, before any work, that the results folder ``path`` can be written (it exists as a
    folder, or can be created); nothing is created. Raises an ``OSError`` naming it."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"{what} {path} is a file, not a folder")
    _writable_folder(path, f"{what} {path}")
    return path


def check_output_file(path: str | Path, what: str = "--out") -> Path:
    """Check, before any work, that the file ``path`` can be written (not a folder; its folder
    writable or creatable); nothing is created. Raises an ``OSError`` naming it."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{what} {path} is a folder, not a file")
    _writable_folder(path.parent, f"{what} {path}")
    return path


def read_json(path: str | Path) -> Any:
    """:func:`loads` of a file; a file that is not JSON is a ``ValueError`` naming it."""
    path = Path(path)
    text = path.read_text()
    try:
        return loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc})") from None
