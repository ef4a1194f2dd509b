"""Sweep files: the grid of parameters that ``qpbench sweep FILE`` runs.

A sweep file (TOML) names the grid:

.. code-block:: toml

    [sweep]
    controllers = ["mpc"]          # any of lqr, mpc, lmpc
    [grid]
    solvers = ["osqp", "piqp"]
    modes = ["hot"]
    profiles = ["default"]
    constraints = ["safe"]
    forms = ["sparse"]             # QP forms: each solver flies those it takes
    horizon = [10, 20, 30]         # N
    safe_set_points = [60]         # K_SS
    safe_set_laps = [1]            # laps in LMPC's safe set
    mpc_lead = [30.0]              # m, MPC's target ahead (named in MPC's points if given)
    tracks = ["paper"]             # bundled names or TOML files
    laps = [3]                     # LMPC laps

Every combination is one point (:class:`Point`): one case flown in its own world (track,
N, K_SS). A form a solver does not take is a point that ends ``unsupported``, as in a
run; MPC has no safe set, so its points ignore ``safe_set_laps``, and only MPC has a
target, so only its points take ``mpc_lead``. The file is untrusted
input: its size, its keys, the types of its values and their ranges are checked before
any point is made, and any fault is one line naming it.
"""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formulations.forms import FORMS
from qpbench.control.scenario import CONSTRAINTS, check_lead, check_tracks
from qpbench.errors import ConfigError
from qpbench.results.readers import Unreadable, one_line, read_bounded
from qpbench.run.cases import CONTROLLERS, DEFAULTS, Case
from qpbench.solvers import MODES, PROFILES, resolve
from qpbench.untrusted import shown
from qpbench.world.track_file import load_track

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


GRID_KEYS = {"solvers": str, "modes": str, "profiles": str, "constraints": str,
             "forms": str, "horizon": int, "safe_set_points": int, "safe_set_laps": int,
             "mpc_lead": float, "tracks": str, "laps": int}
GRID_DEFAULTS = {"modes": list(DEFAULTS.modes), "profiles": list(DEFAULTS.profiles),
                 "constraints": list(DEFAULTS.constraints), "forms": list(DEFAULTS.forms),
                 "horizon": [DEFAULTS.horizon], "safe_set_points": [DEFAULTS.safe_set_points],
                 "safe_set_laps": [1], "tracks": [DEFAULTS.track], "laps": [DEFAULTS.laps]}
SWEPT_NUMBERS = ("horizon", "safe_set_points", "laps")
GRID_LIMITS = {"horizon": 1000, "safe_set_points": 10_000, "safe_set_laps": 64, "laps": 1000,
               "mpc_lead": 10_000}
"""Largest value of each number in a grid: far past any sensible one (the paper's are 30,
60, 1 and 30; those of ``qpbench run``'s options), short of a QP that does not fit in
memory."""
MAX_SAFE_SET_POINTS = GRID_LIMITS["safe_set_points"]
"""The most points in LMPC's safe set, over its laps (K_SS times the laps)."""
MAX_GRID_VALUES = 1000
"""Most values one grid key may list."""
MAX_SWEEP_BYTES = 1 << 20
"""Largest sweep file read (1 MiB)."""
MAX_GRID_POINTS = 10_000
"""Most points a grid may make (a sweep's, a tradeoff's), counted before one is built:
each point is a flight of its own, so a grid past this is a typo or an attack, and its
list alone (1000 values on each of a sweep's 11 keys) would not fit in memory."""


@dataclass(frozen=True)
class Point:
    """One point of a sweep: a case and the world it flies in."""

    case: Case
    track: str
    horizon: int
    safe_set_points: int
    laps: int
    mpc_lead: float | None = None
    """MPC's target lead, m, where the grid names it (else MPC's default and no param)."""

    @property
    def params(self) -> dict[str, Any]:
        """The swept parameters of this point."""
        lead = {} if self.mpc_lead is None else {"mpc_lead_m": self.mpc_lead}
        return {"track": self.track, "horizon": self.horizon,
                "safe_set_points": self.safe_set_points, "laps": self.laps, **lead}

    @property
    def id(self) -> str:
        """The case id with its parameters."""
        lead = "" if self.mpc_lead is None else f"lead={self.mpc_lead:g}/"
        return (f"{self.case.id}/N={self.horizon}/K={self.safe_set_points}/"
                f"laps={self.laps}/{lead}{self.track}")


def load_sweep(path: Path) -> list[Point]:
    """Read and check a sweep file; every combination of its grid, in order.

    The file is untrusted: anything but a valid grid is a :class:`ConfigError` of one line.
    """
    return parse_sweep(read_sweep(path), f"sweep {shown(path)}")


def read_sweep(path: Path) -> str:
    """The text of the sweep file ``path`` (at most :data:`MAX_SWEEP_BYTES`, UTF-8)."""
    try:
        return read_bounded(Path(path), MAX_SWEEP_BYTES).decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"no such sweep file: {shown(path)}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read sweep file {shown(path)}: {exc.strerror or exc}") from exc
    except (UnicodeDecodeError, Unreadable) as exc:
        raise ConfigError(f"cannot read sweep file {shown(path)}: {one_line(exc)}") from exc


def parse_sweep(text: Any, where: str) -> list[Point]:
    """The points of a sweep file's text, checked as a file's are (``where`` names it).

    A resumed sweep parses the text its results stored, by the same rules.
    """
    if not isinstance(text, str) or len(text.encode("utf-8", "replace")) > MAX_SWEEP_BYTES:
        raise ConfigError(f"{where}: not the text of a sweep file of at most "
                          f"{MAX_SWEEP_BYTES} bytes")
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise ConfigError(f"{where}: not valid TOML: nested too deeply") from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of too many digits
        raise ConfigError(f"{where}: not valid TOML: {one_line(exc)}") from exc
    unknown = set(data) - {"sweep", "grid"}
    if unknown or "grid" not in data:
        raise ConfigError(f"{where}: needs a [grid] table and at most a [sweep] table"
                          + (f", not {sorted(unknown)}" if unknown else ""))
    controllers = _controllers(data.get("sweep", {}), where)
    grid = _grid(data["grid"], where, controllers)
    return _points(controllers, grid)


def _controllers(raw: Any, where: str) -> list[str]:
    """The ``[sweep]`` table's controllers (MPC alone by default)."""
    if not isinstance(raw, dict) or set(raw) - {"controllers"}:
        raise ConfigError(f"{where}: [sweep] must be a table holding at most 'controllers'")
    controllers = raw.get("controllers", ["mpc"])
    if not isinstance(controllers, list) or not controllers or \
            any(not isinstance(c, str) or c not in CONTROLLERS for c in controllers):
        raise ConfigError(f"{where}: controllers must be a list of {CONTROLLERS}")
    return controllers


def _grid(raw: Any, where: str, controllers: list[str]) -> dict[str, list[Any]]:
    """The grid's values, checked, and the number of points they make.

    Its tracks must leave a tube in its constraints when MPC or LMPC is swept (LQR has
    none).
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: [grid] must be a table")
    unknown = set(raw) - set(GRID_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown grid key(s) {sorted(unknown)} "
                          f"(known: {', '.join(GRID_KEYS)})")
    if "solvers" not in raw:
        raise ConfigError(f"{where}: the grid needs 'solvers'")
    grid = {**GRID_DEFAULTS, **raw}
    for key, kind in GRID_KEYS.items():
        if key in grid:
            _check_values(key, kind, grid[key], where)
    grid["mpc_lead"] = [float(v) for v in grid["mpc_lead"]] if "mpc_lead" in grid else [None]
    for key, allowed in (("modes", MODES), ("profiles", PROFILES),
                         ("constraints", CONSTRAINTS), ("forms", FORMS)):
        bad = [v for v in grid[key] if v not in allowed]
        if bad:
            raise ConfigError(f"{where}: unknown {key[:-1]} {bad[0]!r} "
                              f"(choose from {', '.join(allowed)})")
    grid["solvers"] = [resolve(s) for s in grid["solvers"]]
    count = grid_points(controllers, grid)
    if count > MAX_GRID_POINTS:
        raise ConfigError(f"{where}: the grid makes {count} points, more than "
                          f"{MAX_GRID_POINTS}: sweep it in parts")
    _check_worlds(grid, where, any(c != "lqr" for c in controllers))
    return grid


def grid_points(controllers: list[str], grid: dict[str, list[Any]]) -> int:
    """How many points :func:`_points` makes of ``grid``, counted without making them.

    Each controller takes the keys it flies: LQR its world's (track, N, K_SS), MPC also
    the case's and its lead, LMPC the case's, its laps and its safe set's laps; repeated
    values are one point.
    """
    sizes = {key: len(set(values)) for key, values in grid.items()}
    world = sizes["tracks"] * sizes["horizon"] * sizes["safe_set_points"]
    case = math.prod(sizes[k] for k in ("constraints", "solvers", "modes", "profiles", "forms"))
    per = {"lqr": world, "mpc": world * case * sizes["mpc_lead"],
           "lmpc": world * case * sizes["laps"] * sizes["safe_set_laps"]}
    return sum(per[c] for c in set(controllers))


def _check_worlds(grid: dict[str, list[Any]], where: str, tube: bool) -> None:
    """What the grid's worlds must hold.

    The safe set's size; each track (loaded now, not in a worker); its tube in each
    constraint form where ``tube``; MPC's lead within its length.
    """
    if max(grid["safe_set_laps"]) * max(grid["safe_set_points"]) > MAX_SAFE_SET_POINTS:
        raise ConfigError(f"{where}: safe_set_laps {max(grid['safe_set_laps'])} with "
                          f"safe_set_points {max(grid['safe_set_points'])} makes more than "
                          f"{MAX_SAFE_SET_POINTS} safe-set points")
    tracks = [load_track(track) for track in grid["tracks"]]
    if tube:
        check_tracks(tracks, grid["constraints"])
    longest = max((v for v in grid["mpc_lead"] if v is not None), default=0.0)
    for track in tracks:
        check_lead(longest, track, f"{where}: mpc_lead")


def _check_values(key: str, kind: type, values: Any, where: str) -> None:
    """A grid key's values: a short non-empty list of ``kind``.

    Names are one line each; numbers run from 1 to their :data:`GRID_LIMITS`.
    """
    if not isinstance(values, list) or not 0 < len(values) <= MAX_GRID_VALUES or \
            any(type(v) is not kind and not (kind is float and type(v) is int) for v in values):
        raise ConfigError(f"{where}: grid {shown(key)} must be a non-empty list of "
                          f"{kind.__name__}s (at most {MAX_GRID_VALUES}), got {_shown(values)}")
    if kind is str and any(not v.isprintable() or len(v) > 1000 for v in values):
        raise ConfigError(f"{where}: grid {shown(key)} values must be one line of printable text")
    limit = GRID_LIMITS.get(key)
    if limit is not None and any(not 1 <= v <= limit for v in values):  # NaN fails too
        raise ConfigError(f"{where}: grid {shown(key)} values must be at least 1 and at most "
                          f"{limit}, got {_shown(values)}")


def _shown(values: Any) -> str:
    """A value of a sweep file, shortened to fit a line."""
    text = repr(values) if not isinstance(values, list) or len(values) <= 20 else \
        f"a list of {len(values)}"
    return text if len(text) <= 80 else text[:77] + "..."


def _points(controllers: list[str], grid: dict[str, list[Any]]) -> list[Point]:
    points = []
    for controller, track, n, k, laps in itertools.product(
            controllers, grid["tracks"], grid["horizon"], grid["safe_set_points"],
            grid["laps"]):
        if controller == "lqr":
            points.append(Point(Case("lqr", None, None, None, track, None), track, n, k, 1))
            continue
        safe_set_laps = grid["safe_set_laps"] if controller == "lmpc" else [1]
        leads = grid["mpc_lead"] if controller == "mpc" else [None]
        for constraints, solver, mode, profile, form, history, lead in itertools.product(
                grid["constraints"], grid["solvers"], grid["modes"], grid["profiles"],
                grid["forms"], safe_set_laps, leads):
            case = Case(controller, solver, mode, profile, track, constraints, form,
                        safe_set_laps=history)
            points.append(Point(case, track, n, k, laps if controller == "lmpc" else 1, lead))
    return list(dict.fromkeys(points))
