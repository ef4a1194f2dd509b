"""The plant a lap was flown on, as ``results.json`` and ``optimal.npz`` record it.

A record is ``{"name": ..., "params": ...}``: the plant's name (``affine``, the paper's
model itself, or ``nonlinear``) and its parameters (null for the affine model, else an
object of numbers and lists of numbers, the plant file's values). A run's is its
``meta.plant``; a run written before plants were recorded was flown on the affine model,
and so was an optimal lap whose file records none. Laps are set side by side only when
their records are equal: another plant, or the same plant with other parameters, is
another experiment.

Both files are untrusted: :func:`plant_record` checks a record's types and finiteness
before anything compares it.
"""

from __future__ import annotations

import math
from typing import Any

from qpbench.results.schema import MapOf, Obj, SchemaError, Spec, Str, check

AFFINE: dict[str, Any] = {"name": "affine", "params": None}
"""The record of the paper's affine model, and of a file that records no plant."""


class _Parameter(Spec):
    """A finite number, or a list of finite numbers (the plant file's drag)."""

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is such a number or list."""
        items = value if isinstance(value, list) else [value]
        for item in items:
            if isinstance(item, bool) or not isinstance(item, int | float) \
                    or not math.isfinite(item):
                raise SchemaError(f"{where} must be a finite number or a list of them, got "
                                  f"{value!r:.40}")


PLANT = Obj({"name": Str(), "params": MapOf(_Parameter(), null=True)})
"""What a plant record must be."""


def plant_record(value: Any, where: str) -> dict[str, Any]:
    """The checked record ``value`` (None: the affine model); ``where`` names it in errors.

    Raises
    ------
    SchemaError
        In one line naming ``where``, when it is not a record of a name and parameters.

    """
    if value is None:
        return dict(AFFINE)
    check(value, PLANT, where)
    return {"name": value["name"], "params": value["params"]}


def plant_difference(found: dict[str, Any], wanted: dict[str, Any]) -> str | None:
    """What differs between two checked records, in a phrase (None: they are equal).

    ``found`` comes first in the phrase: ``plant 'affine', not 'nonlinear'``, or
    ``nonlinear plant with drag [0.05, 0.05, 0.05], not [0.0, 0.0, 0.0]; substeps 2.0, not
    4.0``.
    """
    if found["name"] != wanted["name"]:
        return f"plant '{found['name']}', not '{wanted['name']}'"
    ours, theirs = found["params"] or {}, wanted["params"] or {}
    differing = [key for key in sorted({*ours, *theirs}) if _number(ours.get(key))
                 != _number(theirs.get(key))]
    if not differing:
        return None
    return f"{found['name']} plant with " + "; ".join(
        f"{key} {_shown(ours.get(key))}, not {_shown(theirs.get(key))}" for key in differing)


def _number(value: Any) -> Any:
    """A parameter compared by value: a tuple as the list JSON makes of it, ints as floats."""
    if isinstance(value, list | tuple):
        return [float(v) for v in value]
    return None if value is None else float(value)


def _shown(value: Any) -> str:
    return "none" if value is None else repr(_number(value)).replace("'", "")
