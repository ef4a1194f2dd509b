"""The time-optimal lap's file, ``optimal.npz`` (format "qpbench-optimal", version 2).

Like a lap of ``laps.npz`` it holds the lap's ``position`` (n + 1, 3), ``s``, ``e_l``,
``e_n`` (n + 1,) and ``speed`` (n,), by the simulation's exact projection; with them the
states ``x`` (n + 1, 10) and inputs ``u`` (n, 3), and ``meta``, one JSON text: the format,
its version, the lap time, the steps, the track, the check of the lap against the model and
its bounds, the search's solves and the versions of qpbench and CasADi.

Version 2 adds the plant the lap was flown on, ``plant`` (``{"name", "params"}``, as a
run's ``meta.plant``: :mod:`qpbench.results.plant_record`), and the box it was held to,
``bounds`` (``x_lo``, ``x_hi``: 10 numbers each; ``u_lo``, ``u_hi``: 3). A file without
``plant`` (every file of version 1) is of the paper's affine model; one without
``bounds`` does not say. Version 1 is still read; a reader of version 1 refuses version 2,
whose lap may be of another plant than its runs'. ``qpbench report`` reads the file from
a run's directory to show each LMPC lap's gap to it.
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
from qpbench.results.plant_record import plant_record
from qpbench.results.readers import Unreadable, read_npz, why
from qpbench.results.schema import Num, Obj, Row, SchemaError, check
from qpbench.untrusted import shown

FORMAT = "qpbench-optimal"
VERSION = 2
READS = (1, 2)
"""The versions this qpbench reads."""
FILE_NAME = "optimal.npz"
"""Its name in a run's directory, where the report looks for it."""
ARRAYS = ("position", "s", "e_l", "e_n", "speed", "x", "u")
BOUNDS = ("x_lo", "x_hi", "u_lo", "u_hi")
"""The keys of ``bounds``: the lower and upper bounds of the states and of the inputs."""
_BOUNDS_SPEC = Obj({key: Row((Num(),) * (10 if key[0] == "x" else 3)) for key in BOUNDS})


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
    if meta.get("version") not in READS or isinstance(meta.get("version"), bool):
        raise ResultsError(f"{shown(path)} is version {meta.get('version')!r} of {FORMAT}; this "
                           f"qpbench reads versions {' and '.join(map(str, READS))}")
    steps, time_s = meta.get("steps"), meta.get("lap_time_s")
    if not (isinstance(steps, int) and not isinstance(steps, bool) and steps >= 1
            and isinstance(time_s, (int, float)) and math.isfinite(time_s) and time_s > 0):
        raise ResultsError(f"{shown(path)}: steps must be a whole number >= 1 and lap_time_s a "
                           f"positive number, got {steps!r} and {time_s!r}")
    return _vehicle(meta, path)


def _vehicle(meta: dict[str, Any], path: Path) -> dict[str, Any]:
    """The metadata with its plant checked (none: the affine model) and its bounds, if any."""
    try:
        plant = plant_record(meta.get("plant"), "plant")
        bounds = meta.get("bounds")
        if bounds is not None:
            check(bounds, _BOUNDS_SPEC, "bounds")
    except SchemaError as exc:
        raise ResultsError(f"{shown(path)}: {exc}") from exc
    if bounds is not None and any(lo > hi for side in "xu"
                                  for lo, hi in zip(bounds[f"{side}_lo"], bounds[f"{side}_hi"])):
        raise ResultsError(f"{shown(path)}: bounds: a lower bound is above its upper bound")
    return {**meta, "plant": plant}
