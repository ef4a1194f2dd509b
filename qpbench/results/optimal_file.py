"""The time-optimal lap's file, ``optimal.npz`` (format "qpbench-optimal", version 1).

Like a lap of ``laps.npz`` it holds the lap's ``position`` (n + 1, 3), ``s``, ``e_l``,
``e_n`` (n + 1,) and ``speed`` (n,), by the simulation's exact projection; with them the
states ``x`` (n + 1, 10) and inputs ``u`` (n, 3), and ``meta``, one JSON text: the format,
its version, the lap time, the steps, the track, the check of the lap against the model and
its bounds, the search's solves and the versions of qpbench and CasADi. ``qpbench report``
reads it from a run's directory to show each LMPC lap's gap to it.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.errors import ResultsError
from qpbench.results.files import atomic_write
from qpbench.results.readers import Unreadable, read_npz, why
from qpbench.untrusted import shown

FORMAT = "qpbench-optimal"
VERSION = 1
FILE_NAME = "optimal.npz"
"""Its name in a run's directory, where the report looks for it."""
ARRAYS = ("position", "s", "e_l", "e_n", "speed", "x", "u")


def write_optimal(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Write the lap's arrays (:data:`ARRAYS`) and its metadata, atomically."""
    missing = [key for key in ARRAYS if key not in arrays]
    if missing:
        raise ValueError(f"write_optimal: no {', '.join(missing)}")
    doc = {"format": FORMAT, "version": VERSION, **meta}
    buf = io.BytesIO()
    payload: dict[str, Any] = {k: np.asarray(arrays[k], dtype=float) for k in ARRAYS}
    payload["meta"] = np.array(json.dumps(doc, allow_nan=False))
    np.savez_compressed(buf, **payload)
    atomic_write(path, buf.getvalue())


def read_optimal(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and arrays of an ``optimal.npz``, checked; one-line errors name it."""
    try:
        found = read_npz(path)
    except (OSError, Unreadable) as exc:
        raise ResultsError(f"cannot read the optimal lap {shown(path)}: {why(exc)}") from exc
    meta = _meta(found, path)
    steps = meta["steps"]
    shapes = {"position": (steps + 1, 3), "s": (steps + 1,), "e_l": (steps + 1,),
              "e_n": (steps + 1,), "speed": (steps,), "x": (steps + 1, 10), "u": (steps, 3)}
    for key, shape in shapes.items():
        value = found.get(key)
        if value is None or value.shape != shape or value.dtype.kind != "f" \
                or not np.isfinite(value).all():
            raise ResultsError(f"{shown(path)}: {key} must be finite numbers of shape {shape} "
                               f"(a lap of {steps} steps)")
    return meta, {key: found[key] for key in shapes}


def _meta(found: dict[str, np.ndarray], path: Path) -> dict[str, Any]:
    """The checked metadata: format, version, a whole positive step count, its lap time."""
    raw = found.get("meta")
    try:
        meta = json.loads(str(raw[()])) if raw is not None and raw.dtype.kind == "U" else None
    except (ValueError, IndexError) as exc:
        raise ResultsError(f"{shown(path)}: its meta is not JSON ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ResultsError(f"{shown(path)} is not a qpbench optimal lap (no meta of format "
                           f"'{FORMAT}')")
    if meta.get("version") != VERSION:
        raise ResultsError(f"{shown(path)} is version {meta.get('version')!r} of {FORMAT}; this "
                           f"qpbench reads version {VERSION}")
    steps, time_s = meta.get("steps"), meta.get("lap_time_s")
    if not (isinstance(steps, int) and not isinstance(steps, bool) and steps >= 1
            and isinstance(time_s, (int, float)) and math.isfinite(time_s) and time_s > 0):
        raise ResultsError(f"{shown(path)}: steps must be a whole number >= 1 and lap_time_s a "
                           f"positive number, got {steps!r} and {time_s!r}")
    return meta
