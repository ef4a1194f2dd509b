"""Budget maps: the best lap each solver flies with every step inside a real-time budget.

A budget map is a grid of independent LMPC cases over the knobs that set the QP's size:
the horizon N, the safe set's K_SS points per lap and its laps, per solver and QP form
(each solver flies the forms it takes), flown by the sweep machinery
(:mod:`qpbench.run.grid_run`). Each point records its laps, their excursions, its failed
solves and its call times; the report (:mod:`qpbench.report.budget`) picks, per solver and
form, the fastest last lap of a point whose every call stayed inside ``budget_ms``.

The grid is a :class:`BudgetSpec`, stored in the results' metadata so that ``--resume``
goes on with the grid it began with. Its limits are the sweep file's
(:data:`~qpbench.run.sweep_file.GRID_LIMITS`): a grid past them, or of more than
:data:`MAX_POINTS` points, is refused in one line before anything flies.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from typing import Any

from formulations.forms import FORMS
from qpbench.control.scenario import CONSTRAINTS
from qpbench.errors import ConfigError
from qpbench.run.cases import DEFAULTS, Case
from qpbench.run.sweep_file import GRID_LIMITS, MAX_GRID_VALUES, MAX_SAFE_SET_POINTS, Point
from qpbench.run.tradeoff import own_mode
from qpbench.solvers import backend_class
from qpbench.untrusted import shown

HORIZONS = (10, 20, 30, 45, 60)
"""The default horizons N: the paper's 30, a third of it, and twice it."""
SAFE_SET_POINTS = (30, 60, 120, 240)
"""The default K_SS: the paper's 60, half of it, and four times it."""
SAFE_SET_LAPS = (1, 2, 4)
"""The default laps in the safe set: the paper's one, and up to four."""
BUDGET_MS = 50.0
"""The default budget per call: the 50 ms sampling period (20 Hz)."""
MAX_BUDGET_MS = 3_600_000.0
"""The longest budget taken (an hour per call): anything past it is a typing error."""
QUICK: dict[str, Any] = {"track": "loop", "laps": 3, "horizons": (10, 30),
                         "safe_set_points": (30, 60), "safe_set_laps": (1, 2),
                         "forms": ("sparse",)}
"""The ``--quick`` preset: a short track, few laps, two values of each knob, sparse QPs."""
DEFAULT_FORMS = FORMS
"""Every QP form: each solver flies those it takes."""
MAX_POINTS = 10_000
"""The most points one budget map may fly."""


@dataclass(frozen=True)
class BudgetSpec:
    """The grid of a budget map: who is flown, over which sizes, where, for how long."""

    solvers: tuple[str, ...]
    budget_ms: float = BUDGET_MS
    horizons: tuple[int, ...] = HORIZONS
    safe_set_points: tuple[int, ...] = SAFE_SET_POINTS
    safe_set_laps: tuple[int, ...] = SAFE_SET_LAPS
    forms: tuple[str, ...] = DEFAULT_FORMS
    constraints: tuple[str, ...] = DEFAULTS.constraints
    track: str = DEFAULTS.track
    laps: int = DEFAULTS.laps
    quick: bool = False

    def __post_init__(self) -> None:
        for name in ("solvers", "horizons", "safe_set_points", "safe_set_laps", "forms",
                     "constraints"):
            values = getattr(self, name)
            if not values:
                raise ConfigError(f"a budget map needs at least one of {name}")
            if len(values) > MAX_GRID_VALUES:
                raise ConfigError(f"a budget map's {name} lists {len(values)} values, at most "
                                  f"{MAX_GRID_VALUES}")
        self._check_sizes()
        _check_budget(self.budget_ms)
        _among(self.constraints, CONSTRAINTS, "constraint form")
        _among(self.forms, FORMS, "QP form")
        count = len(self.horizons) * len(self.safe_set_points) * len(self.safe_set_laps) \
            * len(self.solvers) * len(self.forms) * len(self.constraints)
        if count > MAX_POINTS:
            raise ConfigError(f"the grid makes {count} points, more than {MAX_POINTS}")

    def _check_sizes(self) -> None:
        """Each knob within the sweep file's limits, and the safe set within its most points."""
        _whole("laps", (self.laps,), GRID_LIMITS["laps"])
        _whole("horizons", self.horizons, GRID_LIMITS["horizon"])
        _whole("safe_set_points", self.safe_set_points, GRID_LIMITS["safe_set_points"])
        _whole("safe_set_laps", self.safe_set_laps, GRID_LIMITS["safe_set_laps"])
        if max(self.safe_set_laps) * max(self.safe_set_points) > MAX_SAFE_SET_POINTS:
            raise ConfigError(f"safe-set laps {max(self.safe_set_laps)} with K_SS "
                              f"{max(self.safe_set_points)} make more than "
                              f"{MAX_SAFE_SET_POINTS} safe-set points")

    def as_data(self) -> dict[str, Any]:
        """The spec as JSON values (the results' ``meta.budget.spec``)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_data(cls, data: Any, where: str) -> BudgetSpec:
        """The spec a results file stored, checked; ``where`` names the file in errors."""
        try:
            values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                                      for k, v in dict(data).items()}
            return cls(**values)
        except (TypeError, ValueError) as exc:  # ConfigError is a ValueError
            raise ConfigError(f"{shown(where)} holds no readable budget grid: {exc}") from None


def _check_budget(budget: Any) -> None:
    """A number of ms above 0 and at most :data:`MAX_BUDGET_MS`."""
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or \
            not (math.isfinite(budget) and 0 < budget <= MAX_BUDGET_MS):
        raise ConfigError(f"a budget must be a number of ms above 0 and at most "
                          f"{MAX_BUDGET_MS:g}, got {budget!r}")


def _whole(name: str, values: tuple[int, ...], most: int) -> None:
    """Whole numbers from 1 to ``most`` (the sweep file's limit of that knob)."""
    bad = next((v for v in values if isinstance(v, bool) or not isinstance(v, int)
                or not 1 <= v <= most), None)
    if bad is not None:
        raise ConfigError(f"a budget map's {name} must be whole numbers from 1 to {most}, "
                          f"got {bad!r}")


def _among(values: tuple[str, ...], allowed: tuple[str, ...], what: str) -> None:
    bad = [v for v in values if v not in allowed]
    if bad:
        raise ConfigError(f"unknown {what} {bad[0]!r} (choose from {', '.join(allowed)})")


@dataclass(frozen=True)
class BudgetPoint(Point):
    """One point of a budget map: an LMPC case, its world, and its QP form."""

    form: str = FORMS[0]

    @property
    def params(self) -> dict[str, Any]:
        """The sweep's parameters, and the point's safe-set laps and QP form."""
        return {**super().params, "safe_set_laps": self.case.safe_set_laps, "form": self.form}


def plan_points(spec: BudgetSpec) -> list[BudgetPoint]:
    """Every point of the grid, world by world (N, then K_SS), in order.

    Per world, each constraint form, solver, QP form it takes and safe-set size; a solver
    flies in its warmest mode at its default profile.
    """
    points = []
    for n, k in itertools.product(spec.horizons, spec.safe_set_points):
        for constraints, solver, form, laps in itertools.product(
                spec.constraints, spec.solvers, spec.forms, spec.safe_set_laps):
            if form not in backend_class(solver).capabilities.forms:
                continue
            case = Case("lmpc", solver, own_mode(solver), "default", spec.track, constraints,
                        form, safe_set_laps=laps)
            points.append(BudgetPoint(case, spec.track, n, k, spec.laps, form=form))
    return list(dict.fromkeys(points))


def check_grid(spec: BudgetSpec) -> None:
    """Refuse a solver that takes none of the grid's forms: it would fly no point."""
    for solver in spec.solvers:
        takes = backend_class(solver).capabilities.forms
        if not takes & set(spec.forms):
            raise ConfigError(f"--solvers {solver}: it takes none of the forms "
                              f"{', '.join(spec.forms)} (it takes {', '.join(sorted(takes))}; "
                              "see --forms)")
