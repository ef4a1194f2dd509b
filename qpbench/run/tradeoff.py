"""Tradeoff maps: the closed loop's lap against each solver's tolerance and iteration budget.

A tradeoff is a grid of independent LMPC cases, flown by the sweep machinery
(:mod:`qpbench.run.tradeoff_exec`): per constraint form and solver, one case per rung of
the tolerance ladder (profile ``tol=T``) and one per rung of the budget ladder (profile
``iter=B``: the solver's own tolerances, its iterations per solve capped at ``B``), both
realised through the profile table (:mod:`qpbench.solvers.profiles`). Beside them, per
constraint form, the exact reference (:data:`REFERENCE_SOLVERS` at profile ``high``), and
the LQR lap once per track, which every LMPC case starts from.

Per QP form (:attr:`TradeoffSpec.forms`), each solver that takes the form flies its
ladders on it; a solver without tolerance settings in the profile table (qpOASES, whose
only tolerance is its homotopy's) flies no tolerance ladder, one without an iteration limit
no budget ladder. The reference is one per constraint form, whatever the QP forms: an exact
solve is the same closed loop on every form (the forms are one problem, tested), so the
reference flies on its solver's own form, the sparse one where it takes it.

The grid is a :class:`TradeoffSpec`, stored in the results' metadata so that
``--resume`` goes on with the grid it began with.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from formulations.forms import FORMS
from qpbench.control.receding import ON_FAILURE
from qpbench.control.scenario import CONSTRAINTS
from qpbench.errors import ConfigError, UsageError
from qpbench.run.cases import DEFAULTS, Case
from qpbench.run.sweep_file import GRID_LIMITS, MAX_GRID_POINTS, Point
from qpbench.solvers import available, backend_class, resolve
from qpbench.solvers.profiles import (
    BUDGET_UNITS,
    ITERATION_SETTINGS,
    TOLERANCE_SETTINGS,
    budget_profile,
    tolerance_profile,
)
from qpbench.untrusted import shown

TOLERANCES = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
"""The default tolerance ladder."""
BUDGETS = (5, 10, 20, 50, 100, 200, 500)
"""The default budget ladder (iterations per solve)."""
QUICK = {"track": "loop", "laps": 3, "tolerances": (1e-1, 1e-3, 1e-6), "budgets": (5, 25)}
"""The ``--quick`` preset (what CI runs): a short track, few laps, short ladders."""
LADDERS = ("tolerance", "budget")
"""The ladders a tradeoff may fly (``--ladders``; both unless told): a map flown in parts
may fly one ladder in one command and the other in another (:mod:`.tradeoff_merge`)."""
DEFAULT_FORMS = ("sparse",)
"""The QP forms a tradeoff flies unless ``--forms`` says otherwise."""
REFERENCE_SOLVERS = ("piqp", "clarabel")
"""The exact reference's solver, the first of these installed, at profile ``high``
(1e-9), as the open-loop replay picks its reference (:mod:`qpbench.measure.replay`):
interior-point methods, whose iterates converge fast near the answer, so that 1e-9 costs
a few iterations more than their defaults, well inside their own limits. PIQP first: on
the loop track's LMPC laps (safe form, 3 laps) every one of its solves at 1e-9 passes the
harness's check at 1e-9, where Clarabel's miss it on 57 of 1036 steps."""
REFERENCE_PROFILE = "high"
REFERENCE_TOL = 1e-9
"""The tolerance of :data:`REFERENCE_PROFILE` (checked against the profile table in the tests)."""
MAX_RUNGS = 100
"""Most values one ladder may list."""


def parse_tolerances(text: str) -> tuple[float, ...]:
    """``--tolerances``: comma-separated numbers above 0 and below 1, in the given order."""
    values = []
    for item in _items(text, "--tolerances"):
        try:
            value = float(item)
        except ValueError:
            raise UsageError(f"--tolerances: '{_short(item)}' is not a number") from None
        if not (math.isfinite(value) and 0 < value < 1):
            raise UsageError(f"--tolerances: {_short(item)} is not a finite number above 0 "
                             "and below 1")
        values.append(value)
    return tuple(dict.fromkeys(values))


def parse_budgets(text: str) -> tuple[int, ...]:
    """``--budgets``: comma-separated whole numbers of iterations, at least 1."""
    values = []
    for item in _items(text, "--budgets"):
        try:
            value = int(item)
        except ValueError:
            raise UsageError(f"--budgets: '{_short(item)}' is not a whole number") from None
        try:
            budget_profile(value)
        except ConfigError as exc:
            raise UsageError(f"--budgets: {exc}") from None
        values.append(value)
    return tuple(dict.fromkeys(values))


def _items(text: str, option: str) -> list[str]:
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not t for t in items):
        raise UsageError(f"{option} needs a comma-separated list of values, got "
                         f"'{_short(text)}'")
    if len(items) > MAX_RUNGS:
        raise UsageError(f"{option} lists {len(items)} values, at most {MAX_RUNGS}")
    return items


def _short(text: str) -> str:
    """A value as typed, made one printable line of at most 40 characters."""
    shown = "".join(c if c.isprintable() else "?" for c in text)
    return shown if len(shown) <= 40 else shown[:37] + "..."


@dataclass(frozen=True)
class TradeoffSpec:
    """The grid of a tradeoff: who is flown, over which ladders, where, and how long."""

    solvers: tuple[str, ...]
    tolerances: tuple[float, ...] = TOLERANCES
    budgets: tuple[int, ...] = BUDGETS
    constraints: tuple[str, ...] = DEFAULTS.constraints
    track: str = DEFAULTS.track
    laps: int = DEFAULTS.laps
    horizon: int = DEFAULTS.horizon
    safe_set_points: int = DEFAULTS.safe_set_points
    reference: str = REFERENCE_SOLVERS[0]
    on_failure: str = DEFAULTS.on_failure
    forms: tuple[str, ...] = DEFAULT_FORMS
    quick: bool = False
    ladders: tuple[str, ...] = LADDERS

    def __post_init__(self) -> None:
        for name in ("solvers", "tolerances", "budgets", "constraints", "forms", "ladders"):
            if not getattr(self, name):
                raise ConfigError(f"a tradeoff needs at least one of {name}")
        if self.most_points > MAX_GRID_POINTS:
            raise ConfigError(f"a tradeoff of these ladders, solvers and forms makes up to "
                              f"{self.most_points} points, more than {MAX_GRID_POINTS}: fly "
                              "it in parts (qpbench merge joins them)")
        for t in self.tolerances:
            tolerance_profile(t)
        for b in self.budgets:
            budget_profile(b)
        _among(self.constraints, CONSTRAINTS, "constraint form")
        _among(self.forms, FORMS, "QP form")
        _among(self.ladders, LADDERS, "ladder")
        _among((self.on_failure,), ON_FAILURE, "on-failure choice")
        for name in ("laps", "horizon", "safe_set_points"):  # a sweep's limits, stored or not
            value, most = getattr(self, name), GRID_LIMITS[name]
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= most:
                raise ConfigError(f"a tradeoff's {name} must be a whole number from 1 to "
                                  f"{most}, got {repr(value)[:40]}")

    @property
    def most_points(self) -> int:
        """The most points :func:`plan_points` makes of it, counted before any is made.

        The LQR lap, a reference per constraint form, then each rung of each solver per QP
        form and constraint form (as if every solver had both ladders on every form).
        """
        rungs = len(self.tolerances) + len(self.budgets)
        return 1 + len(self.constraints) * (1 + len(self.forms) * len(self.solvers) * rungs)

    def as_data(self) -> dict[str, Any]:
        """The spec as JSON values (the results' ``meta.tradeoff.spec``)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_data(cls, data: Any, where: str) -> TradeoffSpec:
        """The spec a results file stored, checked; ``where`` names the file in errors."""
        try:
            values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                                      for k, v in dict(data).items()}
            return cls(**values)
        except (TypeError, ValueError) as exc:  # ConfigError is a ValueError
            raise ConfigError(f"{shown(where)} holds no readable tradeoff grid: {exc}") from None


def _among(values: tuple[str, ...], allowed: tuple[str, ...], what: str) -> None:
    bad = [v for v in values if v not in allowed]
    if bad:
        raise ConfigError(f"unknown {what} {bad[0]!r} (choose from {', '.join(allowed)})")


def reference_solver(name: str | None) -> str:
    """The reference's backend: ``name``, else the first of :data:`REFERENCE_SOLVERS` installed."""
    if name is not None:
        return resolve(name)
    found = [s for s in REFERENCE_SOLVERS if s in available()]
    if not found:
        raise UsageError(f"the exact reference needs one of {', '.join(REFERENCE_SOLVERS)} "
                         "installed, or --reference naming another solver")
    return found[0]


def check_settings(settings: dict[str, dict[str, Any]]) -> None:
    """Refuse ``--set`` values of the settings the ladders vary (they would hide the ladder)."""
    for solver, values in settings.items():
        varied = set(TOLERANCE_SETTINGS.get(backend_class(solver).solver, {}))
        varied.add(ITERATION_SETTINGS.get(backend_class(solver).solver, ""))
        clash = sorted(varied & set(values))
        if clash:
            raise UsageError(f"--set {solver}.{clash[0]}: the tradeoff's ladders set it")


@dataclass(frozen=True)
class TradeoffPoint(Point):
    """One point of a tradeoff: a case, its world, and its rung of a ladder."""

    axis: str = "tolerance"
    """``tolerance``, ``budget``, ``reference`` or ``lqr``."""
    value: float | None = None
    """The rung: a tolerance, a budget, the reference's tolerance, or None (LQR)."""
    form: str = FORMS[0]
    """The QP form the point's solver sees (also the case's)."""

    @property
    def params(self) -> dict[str, Any]:
        """The sweep's parameters, and the point's axis, rung and QP form."""
        return {**super().params, "axis": self.axis, "value": self.value, "form": self.form}


def plan_points(spec: TradeoffSpec) -> list[TradeoffPoint]:
    """Every point of the grid, in order.

    The LQR lap first; then per constraint form the reference, and per QP form and
    constraint form each solver's tolerance ladder and budget ladder (those it has, on the
    forms it takes).
    """
    lqr = Case("lqr", None, None, None, spec.track, None)
    points = [TradeoffPoint(lqr, spec.track, spec.horizon, spec.safe_set_points, 1,
                            axis="lqr")]
    reference = own_form(spec.reference, spec.forms)
    points += [_point(spec, reference, constraints, spec.reference, REFERENCE_PROFILE,
                      "reference", REFERENCE_TOL) for constraints in spec.constraints]
    for form in spec.forms:
        for constraints in spec.constraints:
            for solver in spec.solvers:
                points += [_point(spec, form, constraints, solver, *rung)
                           for rung in ladders(spec, solver, form)]
    return list(dict.fromkeys(points))


def ladders(spec: TradeoffSpec, solver: str, form: str) -> list[tuple[str, str, float]]:
    """A solver's rungs on a form, ``(profile, axis, value)``: none on a form it does not take."""
    cls = backend_class(solver)
    if form not in cls.capabilities.forms:
        return []
    rungs: list[tuple[str, str, float]] = []
    if TOLERANCE_SETTINGS.get(cls.solver) and "tolerance" in spec.ladders:
        rungs += [(tolerance_profile(t), "tolerance", t) for t in spec.tolerances]
    if cls.solver in ITERATION_SETTINGS and "budget" in spec.ladders:
        rungs += [(budget_profile(b), "budget", b) for b in spec.budgets]
    return rungs


def own_form(solver: str, forms: tuple[str, ...]) -> str:
    """The form a solver flies the reference on: sparse if it takes it, else one it takes.

    Among ``forms`` first (the grid's), else in :data:`FORMS` order.
    """
    takes = backend_class(solver).capabilities.forms
    for name in ("sparse", *forms, *FORMS):
        if name in takes:
            return name
    raise ConfigError(f"{solver} takes no QP form")  # pragma: no cover - every backend takes one


def budget_units(solvers: tuple[str, ...]) -> dict[str, str]:
    """What the budget caps, per solver whose budget caps other iterations than it counts.

    The results' ``meta.tradeoff.budget_units``: the report says so beside its answers.
    """
    units = {name: BUDGET_UNITS.get(backend_class(name).solver) for name in solvers}
    return {name: unit for name, unit in units.items() if unit}


def check_grid(spec: TradeoffSpec) -> None:
    """Refuse a solver that would fly no point: no form it takes, or no setting to vary."""
    for solver in spec.solvers:
        if any(ladders(spec, solver, form) for form in spec.forms):
            continue
        cls = backend_class(solver)
        takes = cls.capabilities.forms
        if not takes & set(spec.forms):
            raise UsageError(f"--solvers {solver}: it takes none of the forms "
                             f"{', '.join(spec.forms)} (it takes {', '.join(sorted(takes))}; "
                             "see --forms)")
        if len(spec.ladders) == len(LADDERS):
            raise UsageError(f"--solvers {solver}: it has neither a tolerance nor an "
                             "iteration limit the ladders could set")
        what = {"tolerance": "tolerance", "budget": "iteration limit"}[spec.ladders[0]]
        raise UsageError(f"--solvers {solver}: it has no {what} the ladders could set "
                         "(see --ladders)")


def _point(spec: TradeoffSpec, form: str, constraints: str, solver: str, profile: str,
           axis: str, value: float) -> TradeoffPoint:
    """An LMPC point of the grid."""
    case = Case("lmpc", solver, own_mode(solver), profile, spec.track, constraints, form)
    return TradeoffPoint(case, spec.track, spec.horizon, spec.safe_set_points, spec.laps,
                         axis=axis, value=value, form=form)


def own_mode(solver: str) -> str:
    """The mode a solver flies in: ``hot`` where it can, else its warmest."""
    modes = backend_class(solver).capabilities.modes
    return "hot" if "hot" in modes else modes[-1]
