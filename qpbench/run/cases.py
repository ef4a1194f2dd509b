"""Cases (controller x solver x mode x profile x constraints x form, on one track), defaults.

The defaults here are the experiment's, as the paper ran it: the command line, sweeps and
the library all take them from :data:`DEFAULTS`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from formulations.forms import FORMS
from qpbench.control.receding import ON_FAILURE
from qpbench.control.safe_set import SAFE_SET_FROM
from qpbench.control.scenario import HORIZON, SAFE_SET_POINTS
from qpbench.errors import ConfigError, QPBenchError
from qpbench.solvers import backend_class
from qpbench.solvers.guard import SOLVE_LIMIT_S
from qpbench.untrusted import shown
from qpbench.world.sim import LapLimits

CONTROLLERS = ("lqr", "mpc", "lmpc")


@dataclass(frozen=True)
class Defaults:
    """What a run does when it is not told otherwise."""

    solvers: tuple[str, ...] = ("osqp",)
    controllers: tuple[str, ...] = CONTROLLERS
    track: str = "paper"
    laps: int = 30
    """LMPC laps, as in the paper."""
    horizon: int = HORIZON
    safe_set_points: int = SAFE_SET_POINTS
    modes: tuple[str, ...] = ("hot",)
    profiles: tuple[str, ...] = ("default",)
    constraints: tuple[str, ...] = ("safe",)
    forms: tuple[str, ...] = ("sparse",)
    """The forms the QPs are handed to the solvers in (:data:`formulations.forms.FORMS`)."""
    case_timeout_s: float = 3600.0
    """Wall-clock limit of one case in its worker process."""
    solve_limit_s: float = SOLVE_LIMIT_S
    """How long a worker waits for one solve before it counts as hung."""
    on_failure: str = "answer"
    """What a failed step applies (:data:`qpbench.control.receding.ON_FAILURE`)."""


DEFAULTS = Defaults()


@dataclass(frozen=True)
class Case:
    """One combination to run."""

    controller: str
    solver: str | None
    mode: str | None
    profile: str | None
    track: str
    constraints: str | None
    form: str | None = None
    """The QP's form for the solver (None for LQR, and read as ``sparse`` where absent)."""
    safe_set_laps: int = 1
    """Laps in LMPC's safe set (1, the paper's); others name the case ``.../L4``."""
    plant: str = "affine"
    """What the laps are flown on: ``affine`` (the model, the paper's) or ``nonlinear``
    (which names the case ``.../nonlinear``)."""
    model: str = "affine"
    """What MPC and LMPC predict with: ``affine`` (the paper's) or ``ltv`` (which names the
    case ``.../ltv``)."""

    def __post_init__(self) -> None:
        if self.form is None and self.solver is not None:
            object.__setattr__(self, "form", "sparse")
        if self.form is not None and self.form not in FORMS:
            raise ConfigError(f"unknown form '{self.form}' (choose from {', '.join(FORMS)})")

    @property
    def id(self) -> str:
        """A short unique name, used as a key in the tables (the paper's axes unnamed).

        The sparse form, the one-lap safe set and the affine plant are left out of it, so a
        case keeps the name it had before those axes.
        """
        form = None if self.form == "sparse" else self.form
        parts = [self.controller, self.solver, self.mode, self.profile, self.constraints, form]
        if self.safe_set_laps != 1:
            parts.append(f"L{self.safe_set_laps}")
        if self.plant != "affine":
            parts.append(self.plant)
        if self.model != "affine":
            parts.append(self.model)
        return "/".join(p for p in parts if p)

    @property
    def columns(self) -> tuple[str | None, ...]:
        """The case's own columns of each of its rows in ``solves.csv``."""
        return (self.id, self.controller, self.solver, self.mode, self.profile,
                self.constraints)


CASE_COLUMNS = ("case", "controller", "solver", "mode", "profile", "constraints")
"""The form is not a column of its own: a case's id names it (all but the sparse form's)."""
"""The names of :attr:`Case.columns`, the first columns of ``solves.csv``."""


InputRange = tuple[tuple[float, ...], tuple[float, ...]]
"""The inputs' lower and upper bounds, as plain numbers (a run's options cross processes)."""


@dataclass(frozen=True)
class RunOptions:
    """Experiment-wide settings."""

    laps: int = DEFAULTS.laps
    settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per-solver settings (``--set osqp.max_iter=20000``)."""
    limits: LapLimits = LapLimits()
    """When an unfinished lap is ended as failed."""
    budget_ms: float | None = None
    """A real-time budget per backend call; the results count the calls over it."""
    record: bool = False
    """Record the case's QP sequence (:class:`qpbench.measure.trace.TraceRecorder`)."""
    record_laps: int | None = None
    """Record only the case's first laps, this many (None: every lap)."""
    solve_limit_s: float = DEFAULTS.solve_limit_s
    """How long a worker waits for one solve before it counts as hung (:mod:`.isolation`)."""
    guarded: bool = False
    """Run each solve in a guard process that stops it after ``solve_limit_s``."""
    on_failure: str = DEFAULTS.on_failure
    """What a failed step applies: ``answer`` (the solver's answer when its planned inputs
    hold their bounds, else the shifted plan) or ``shifted`` (always the shifted plan)."""
    safe_set_from: str = "last"
    """Which laps a multi-lap safe set takes: the ``last`` flown or the ``fastest``."""
    input_bounds: InputRange | None = None
    """The actuators' range each lap's inputs are judged against: the world's (the
    vehicle's in the ``ltv`` model); None for the paper's ``|u| <= (15, 5, 20)``."""

    def __post_init__(self) -> None:
        if self.on_failure not in ON_FAILURE:
            raise ConfigError(f"unknown on-failure choice '{self.on_failure}' (choose from "
                              f"{', '.join(ON_FAILURE)})")
        if self.safe_set_from not in SAFE_SET_FROM:
            raise ConfigError(f"unknown safe-set rule {shown(self.safe_set_from)} (choose from "
                              f"{', '.join(SAFE_SET_FROM)})")


def plan_cases(
    controllers: list[str], solvers: list[str], modes: list[str], profiles: list[str],
    constraints: list[str], track: str, *, safe_set_laps: tuple[int, ...] = (1,),
    plant: str = "affine", forms: tuple[str, ...] | list[str] = ("sparse",),
    model: str = "affine",
) -> list[Case]:
    """Every case the options ask for; LQR once, the others per solver setting and form.

    LMPC's cases are made once per ``safe_set_laps``; MPC has no safe set. Every case is
    flown on ``plant``, MPC and LMPC predicting with ``model``.
    """
    cases = []
    for controller in controllers:
        if controller == "lqr":
            cases.append(Case("lqr", None, None, None, track, None, plant=plant, model=model))
            continue
        for laps in safe_set_laps if controller == "lmpc" else (1,):
            for tube in constraints:
                for solver in solvers:
                    for mode in modes:
                        cases.extend(
                            Case(controller, solver, mode, profile, track, tube, form,
                                 laps, plant, model)
                            for profile in profiles for form in forms
                        )
    return cases


def case_settings(case: Case, options: RunOptions) -> dict[str, Any] | None:
    """The solver settings a case ran with (pinned, profile, user), or None without a solver."""
    if not case.solver:
        return None
    try:
        cls = backend_class(case.solver)
    except QPBenchError:
        return None  # not installed or unknown: the case's status says so
    settings = cls.effective_settings(case.profile or "default",
                                      options.settings.get(case.solver, {}),
                                      case.form or "sparse")
    return json.loads(json.dumps(settings, default=str))  # plain JSON values, whatever was set
