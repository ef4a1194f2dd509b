"""What every backend is: capabilities, modes, accuracy profiles, results, the solve cycle.

A backend solves a sequence of QPs that share one :class:`~formulations.qp.SparseQP`
pattern. The harness hands it each step's :class:`~formulations.qp.QPUpdate` and a warm
start hint; the backend honours its mode:

``cold``
    a fresh setup every step, no hint;
``warm``
    a fresh setup every step, started from the hint;
``hot``
    one persistent workspace, updated in place, started from the hint where the solver
    takes one.

Conversion of data happens before the clock starts; setup, update and solve are timed
apart with ``perf_counter_ns``.
"""

from __future__ import annotations

import enum
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from formulations.qp import QPUpdate, SparseQP, WarmStart
from qpbench.errors import ConfigError, Unsupported
from qpbench.interrupts import raise_pending
from qpbench.solvers.profiles import accept_tolerance, check_profile, profile_settings
from qpbench.solvers.settings import blame, check_values, coerced

MODES = ("cold", "warm", "hot")


class Status(str, enum.Enum):
    """Outcome of one solve, as the backend reports it (before the harness checks it).

    Each member is also its value as text (``Status.SOLVED == "solved"``, and ``str`` of it
    is ``"solved"``), so a solve record keeps the member itself and files get the text.
    """

    SOLVED = "solved"
    INACCURATE = "inaccurate"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    NUMERICAL = "numerical"
    NOT_FOUND = "not_found"
    """No solution, and no reason given (the generic path: qpsolvers says only that)."""
    ERROR = "error"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Capabilities:
    """What a backend can do; the harness reads these instead of solver names."""

    sparse: bool = True
    warm_primal: bool = False
    warm_dual: bool = False
    update: frozenset[str] = frozenset()
    """Data a persistent workspace can take in place: any of q, l, u, A, P. Hot mode needs
    q, l, u and A, and on a sequence whose ``P`` changes (the condensed form of time-varying
    stages, :attr:`~formulations.qp.SparseQP.P_changes`) P as well."""
    time_limit: bool = False
    duals: bool = True
    forms: frozenset[str] = frozenset({"sparse"})
    """The forms of the QP it takes (:data:`formulations.forms.FORMS`)."""

    @property
    def modes(self) -> tuple[str, ...]:
        """The modes this backend can honour."""
        modes = ["cold"]
        if self.warm_primal:
            modes.append("warm")
        if {"q", "l", "u", "A"} <= self.update:
            modes.append("hot")
        return tuple(modes)


@dataclass(frozen=True)
class SolveResult:
    """One solve: the solution in canonical form and how long each part took."""

    status: Status
    x: np.ndarray | None
    y: np.ndarray | None
    """Row multipliers of ``l <= Az <= u``, positive where the upper bound is active."""
    iterations: int
    setup_ns: int = 0
    update_ns: int = 0
    solve_ns: int = 0
    solver_time_s: float | None = None
    """The solver's own timer, where it reports one."""
    message: str = ""
    call_ns: int | None = None
    """The whole backend call, where it was timed apart from the caller (a guard process)."""
    form_ns: int = 0
    """The form's own work around the call (condensing, the hint, the expansion to the
    sparse answer): part of the step's cost, outside the backend call and its harness
    overhead (:mod:`qpbench.solvers.forms`)."""
    solver_residuals: tuple[float, float, float, float] | None = None
    """The solver's own largest residuals of this solve, where it reports them: stationarity,
    equalities, inequalities and complementarity (HPIPM's ``max_res_stat``, ``_eq``,
    ``_ineq``, ``_comp``), beside the harness's own judgement of the answer."""

    @classmethod
    def crashed(cls, exc: Exception) -> SolveResult:
        """A backend call that raised: one failed solve, its message naming the exception.

        The one rule for a crash, wherever a backend is called (the controller, a guard
        process, the replay): it costs that solve, never the run.
        """
        return cls(Status.ERROR, None, None, 0, message=f"{type(exc).__name__}: {exc}")


@dataclass
class Backend(ABC):
    """A solver used over a sequence of same-pattern QPs, in one mode and profile.

    Settings are merged in this order: the backend's pinned settings (quiet output, no
    wall-clock-dependent behaviour, one thread), the profile's tolerances from
    :data:`qpbench.solvers.profiles.TOLERANCE_SETTINGS`, then the user's own.
    """

    name: ClassVar[str]
    solver: ClassVar[str]
    """The solver's name in qpsolvers (the key of the profile table)."""
    package: ClassVar[str]
    """The distribution that provides the solver (what ``pip install`` takes)."""
    extra: ClassVar[str]
    """The qpbench extra that installs it ("" when qpbench always installs it)."""
    capabilities: ClassVar[Capabilities]
    pinned: ClassVar[dict[str, Any]] = {}
    """Settings every run uses, so that runs are quiet and repeatable."""
    workspace_settings: ClassVar[frozenset[str]] = frozenset()
    """Pinned settings that only this backend's workspace needs (not its generic twin)."""
    form_pinned: ClassVar[dict[str, dict[str, Any]]] = {}
    """Settings that follow the form, over :attr:`pinned` (a solver whose practitioner's
    choice depends on how the QP is posed: PIQP's KKT solver on the stage-wise form)."""

    qp: SparseQP
    mode: str = "hot"
    profile: str = "default"
    settings: dict[str, Any] = field(default_factory=dict)
    form: str = "sparse"
    """The form ``qp`` is posed in (its name in :data:`formulations.forms.FORMS`)."""
    _ready: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"unknown mode '{self.mode}' (choose from {', '.join(MODES)})")
        if self.form not in self.capabilities.forms:
            raise Unsupported(f"{self.name} does not take the {self.form} form (it takes "
                              f"{', '.join(sorted(self.capabilities.forms))})")
        if self.mode not in self.capabilities.modes:
            raise Unsupported(f"{self.name} cannot run in mode '{self.mode}' "
                              f"(it supports {', '.join(self.capabilities.modes)})")
        if self.mode == "hot" and self.qp.P_changes and "P" not in self.capabilities.update:
            raise Unsupported(f"{self.name} cannot run in mode 'hot' on this sequence: its P "
                              f"changes at every step (the condensed form of time-varying "
                              f"stages) and {self.name}'s workspace takes no P in place; run "
                              f"it cold or warm")
        check_profile(self.profile)
        merged = self.effective_settings(self.profile, self.settings, self.form)
        check_values(self.name, merged, self.settings_object())  # cheap; no solver setup
        reason = self.form_refuses(self.form, merged)
        if reason is not None:
            raise Unsupported(reason)
        self.solver_settings = merged

    @classmethod
    def effective_settings(cls, profile: str, settings: dict[str, Any],
                           form: str = "sparse") -> dict[str, Any]:
        """The settings the solver runs with: pinned, the form's, the profile's, ``settings``."""
        return {**cls.pinned, **cls.form_pinned.get(form, {}),
                **profile_settings(cls.solver, profile), **settings}

    @classmethod
    def form_refuses(cls, form: str, settings: dict[str, Any]) -> str | None:
        """Why ``settings`` cannot be run on ``form`` (one line), or None when they can."""
        return None

    @property
    def accept_tolerance(self) -> float:
        """The share of its own scale by which the harness lets a row or variable be off."""
        return accept_tolerance(self.profile)

    @property
    def takes_hint(self) -> bool:
        """Whether a solve starts from its hint: a warm-starting solver, not in cold mode."""
        return self.mode != "cold" and self.capabilities.warm_primal

    @staticmethod
    @abstractmethod
    def version() -> str:
        """The solver's version string."""

    @classmethod
    def build(cls) -> dict[str, str]:
        """What the solver's build is, beyond its version (results' ``meta.solver_builds``).

        Empty unless the build changes what its figures mean (HPIPM's BLASFEO target).
        """
        return {}

    @classmethod
    def settings_object(cls) -> Any:
        """A fresh settings object of the solver, holding its defaults (None: not known).

        Its public attributes are the settings the solver has; their values give each
        setting's type and sign (:mod:`qpbench.solvers.settings`).
        """
        return None

    @classmethod
    def rejects(cls, settings: dict[str, Any]) -> str | None:
        """Why the solver's own validation refuses ``settings``, or None when it takes them.

        A backend whose solver checks its settings when it sets a problem up asks it here,
        on :func:`~qpbench.solvers.settings.tiny_qp`; the base class asks nothing.
        """
        return None

    @classmethod
    def coerce_settings(cls, settings: dict[str, Any]) -> dict[str, Any]:
        """``settings`` from a command line, in the solver's own types.

        ``1`` for true, ``1e3`` for a whole number (:func:`~qpbench.solvers.settings.coerced`).
        """
        return coerced(settings, cls.settings_object())

    @classmethod
    def check_settings(cls, settings: dict[str, Any]) -> None:
        """Raise :class:`ConfigError` for a setting or value the solver does not take.

        Names, types and signs are judged against :meth:`settings_object`, then the
        solver's own validation (:meth:`rejects`) judges the values, with the pinned ones.
        Run it once before any work: it sets a one-variable problem up.
        """
        check_values(cls.name, settings, cls.settings_object())
        blame(cls.name, settings, cls.pinned, cls.rejects)

    def _convert(self) -> None:
        """Convert ``self.qp`` to the solver's form ahead of a setup (untimed)."""

    @abstractmethod
    def _setup(self) -> None:
        """Build a fresh workspace from ``self.qp`` (whose values are current)."""

    @abstractmethod
    def _update(self, update: QPUpdate) -> None:
        """Write an update into the persistent workspace.

        Where ``self.qp.P_changes``, the update carries ``P_values`` (which ``self.qp.P.data``
        holds too): a backend that declares P in :attr:`Capabilities.update` takes them.
        """

    @abstractmethod
    def _warm_start(self, hint: WarmStart) -> None:
        """Give the workspace a starting point."""

    @abstractmethod
    def _solve(self) -> SolveResult:
        """Solve with the current workspace (times other than solve are filled in later)."""

    def close(self) -> None:
        """Let the workspace go (a guard's process ends here; an in-process one needs nothing)."""

    def solve(self, update: QPUpdate, hint: WarmStart | None) -> SolveResult:
        """Solve the next QP of the sequence, honouring the mode.

        ``self.qp`` must already hold the update's values (a formulation writes them
        there); a fresh setup reads it, a hot workspace takes ``update``. An interrupt
        that arrived during the native calls is raised when they return, whatever the
        solver made of it (:func:`~qpbench.interrupts.raise_pending`).
        """
        try:
            return self._cycle(update, hint)
        finally:
            raise_pending()

    def _cycle(self, update: QPUpdate, hint: WarmStart | None) -> SolveResult:
        """:meth:`solve`'s setup or update, hint and solve, each timed apart."""
        setup_ns = update_ns = 0
        if self.mode == "hot" and self._ready:
            t0 = time.perf_counter_ns()
            self._update(update)
            update_ns = time.perf_counter_ns() - t0
        else:
            self._convert()  # before the clock
            t0 = time.perf_counter_ns()
            self._setup()
            setup_ns = time.perf_counter_ns() - t0
            self._ready = True
        if hint is not None and self.takes_hint:
            t0 = time.perf_counter_ns()
            self._warm_start(hint)
            update_ns += time.perf_counter_ns() - t0
        result = self._solve()
        return SolveResult(
            result.status, result.x, result.y, result.iterations, setup_ns, update_ns,
            result.solve_ns, result.solver_time_s, result.message,
            solver_residuals=result.solver_residuals,
        )


def timed(fn: Any, *args: Any, **kwargs: Any) -> tuple[Any, int]:
    """Call ``fn`` and return its value and the elapsed ``perf_counter_ns``."""
    t0 = time.perf_counter_ns()
    value = fn(*args, **kwargs)
    return value, time.perf_counter_ns() - t0
