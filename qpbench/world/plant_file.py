"""Plant parameter files: TOML loading and validation, as track files are.

A plant file has the keys of :class:`qpbench.world.plant.PlantParameters`, every one
required: ``gravity``, ``thrust_gain``, ``thrust_map_error`` (numbers), ``drag`` (three
numbers), ``substeps`` (a whole number), and the bounds the vehicle holds, ``max_tilt``,
``max_tilt_rate`` and ``max_thrust`` (numbers); the bundled ``nonlinear.toml`` documents
each.
Every broken rule is a :class:`~qpbench.errors.ConfigError` of one line naming the file,
the key and the rule.
"""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path
from typing import Any

from qpbench.errors import ConfigError
from qpbench.untrusted import open_regular, shown
from qpbench.world.drone import DroneModel
from qpbench.world.plant import PLANTS, NonlinearPlant, PlantParameters
from qpbench.world.values import finite_number

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

MAX_PLANT_BYTES = 1 << 16
"""Largest plant file read (64 KiB; the bundled one is under 2 KiB)."""
_NUMBERS = ("gravity", "thrust_gain", "thrust_map_error")
_BOUNDS = ("max_tilt", "max_tilt_rate", "max_thrust")
_KEYS = {*_NUMBERS, *_BOUNDS, "drag", "substeps"}


def bundled_plant_file() -> str:
    """The text of the bundled ``nonlinear.toml``."""
    return (resources.files("qpbench.world.plants") / "nonlinear.toml").read_text("utf-8")


def load_plant(name: str, model: DroneModel, path: Path | None = None) -> NonlinearPlant | None:
    """The plant ``--plant`` names: None for ``affine`` (the model itself), else nonlinear.

    ``path`` is a plant file (``--plant-file``), the bundled one when None.
    """
    if name not in PLANTS:
        raise ConfigError(f"unknown plant {shown(name)} (choose from {', '.join(PLANTS)})")
    if name == "affine":
        if path is not None:
            raise ConfigError("--plant-file is the nonlinear plant's; give --plant nonlinear")
        return None
    text, label = (bundled_plant_file(), "'nonlinear'") if path is None else _read(path)
    return NonlinearPlant(model, parse_plant(text, label))


def _read(path: Path) -> tuple[str, str]:
    label = shown(path)
    try:
        with open_regular(path) as fh:
            data = fh.read(MAX_PLANT_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"plant file {label}: cannot read: {exc.strerror or exc}") from exc
    if len(data) > MAX_PLANT_BYTES:
        raise ConfigError(f"plant file {label}: larger than {MAX_PLANT_BYTES} bytes")
    try:
        return data.decode("utf-8"), label
    except UnicodeDecodeError:
        raise ConfigError(f"plant file {label}: cannot read: not UTF-8 text") from None


def parse_plant(text: str, label: str = "<text>") -> PlantParameters:
    """Validated parameters from a plant file's text; one-line errors name the key."""
    where = f"plant file {label}"
    try:
        data = tomllib.loads(text)
    except (ValueError, RecursionError) as exc:  # TOMLDecodeError, or too deep
        raise ConfigError(f"{where}: not valid TOML: {' '.join(str(exc).split())}") from None
    unknown, missing = set(data) - _KEYS, _KEYS - set(data)
    if unknown or missing:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}" if unknown
                          else f"{where}: missing {', '.join(sorted(missing))}")
    values = {key: _number(data[key], f"{where}: {shown(key)}") for key in (*_NUMBERS, *_BOUNDS)}
    drag = data["drag"]
    if not isinstance(drag, list) or len(drag) != 3:
        raise ConfigError(f"{where}: 'drag' must be an array of three numbers (x1, x2, x3)")
    substeps = data["substeps"]
    if isinstance(substeps, bool) or not isinstance(substeps, int):
        raise ConfigError(f"{where}: 'substeps' must be a whole number, got {substeps!r}")
    d1, d2, d3 = (_number(d, f"{where}: 'drag'") for d in drag)
    try:
        return PlantParameters(values["gravity"], values["thrust_gain"],
                               values["thrust_map_error"], (d1, d2, d3), substeps,
                               *(values[key] for key in _BOUNDS))
    except ValueError as exc:
        raise ConfigError(f"{where}: {str(exc).removeprefix('PlantParameters.')}") from None


def _number(value: Any, where: str) -> float:
    return finite_number(value, where, ConfigError)
