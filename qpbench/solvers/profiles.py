"""Accuracy profiles, and the one table that maps them to each solver's settings.

The profiles are qpbenchmark's: ``default`` keeps the solver's own settings; ``low``,
``mid`` and ``high`` set the solver's absolute tolerances to 1e-3, 1e-6 and 1e-9 and its
relative ones to 0. A profile changes tolerances only: iteration limits stay the solver's
own, so a solver that cannot reach a tolerance on these problems fails in bounded time
and the failure is recorded.

The harness judges every answer itself (:mod:`qpbench.measure.acceptance`), each row and
each variable against its own scale, with the profile's tolerance (1e-3 for ``default``):
no row off by more than that share of its size (``max(1, |bound|)`` for a variable's
bound), no variable's stationarity off by more than that share of its terms, and no
answer more than one step (0.05 s) of lap time above its dual bound where the objective
counts lap time (else its gap within the tolerance, relative to the objective). A row's
scale is at least 1, so an answer that meets an absolute tolerance of 1e-3 on every row
holds its rows; the solvers' own residuals are not per row, so meeting their settings
does not guarantee it.

The names follow qpbenchmark's ``solver_settings.py`` where it has them; for cvxopt,
ecos and kvxopt the gap tolerances are set too, qtqp and sip come from their
qpsolvers interfaces, and hpipm's are its four absolute residual limits (it has no
relative ones), under HPIPM's own names (``tol_stat``, as qpsolvers' interface and the
native backend set them) and, for ``hpipm-casadi``, as CasADi passes them; qpoases, an
exact active-set method reached through CasADi, has none. Keys are the solver names
qpsolvers uses (and ``hpipm-casadi``); each setting is marked ``ABS`` (takes the profile's
tolerance) or ``REL`` (takes 0). A solver with no tolerance
to set (an exact active-set method) maps to an empty table and honours every profile;
a solver missing from the table honours ``default`` only.

Two parametrised profiles serve ``qpbench tradeoff``:

``tol=T``
    the tolerance ladder: the ``low``/``mid``/``high`` rule with ``T`` for the profile's
    tolerance (``tol=1e-06`` sets what ``mid`` sets), the harness judging at ``T`` too;
``iter=B``
    the budget ladder: the solver's own tolerances, and its iteration limit
    (:data:`ITERATION_SETTINGS`) set to ``B``: a deterministic cap on iterations per
    solve, never a wall clock. The harness judges at the ``default`` tolerance.

Their names are made by :func:`tolerance_profile` and :func:`budget_profile`, so that a
value has one spelling (a results file's ``profile`` names its point).
"""

from __future__ import annotations

import math
from typing import Any

from qpbench.errors import ConfigError, Unsupported

PROFILES = ("default", "low", "mid", "high")
PROFILE_TOL = {"default": None, "low": 1e-3, "mid": 1e-6, "high": 1e-9}
"""Absolute tolerance of each profile; ``default`` keeps the solver's own."""
DEFAULT_ACCEPT = 1e-3
"""The share of a row's size (and of a variable's terms) by which the harness lets an
answer be off under the ``default`` profile."""

ABS, REL = "abs", "rel"
TOLERANCE_SETTINGS: dict[str, dict[str, str]] = {
    "clarabel": {"tol_feas": ABS, "tol_gap_abs": ABS, "tol_gap_rel": REL},
    "cvxopt": {"feastol": ABS, "abstol": ABS, "reltol": REL},
    "daqp": {"primal_tol": ABS, "dual_tol": ABS},
    "ecos": {"feastol": ABS, "abstol": ABS, "reltol": REL},
    "highs": {"primal_feasibility_tolerance": ABS, "dual_feasibility_tolerance": ABS},
    "hpipm": {"tol_stat": ABS, "tol_eq": ABS, "tol_ineq": ABS, "tol_comp": ABS},
    "hpipm-casadi": {"res_g_max": ABS, "res_b_max": ABS, "res_d_max": ABS, "res_m_max": ABS},
    "kvxopt": {"feastol": ABS, "abstol": ABS, "reltol": REL},
    "osqp": {"eps_abs": ABS, "eps_rel": REL},
    "piqp": {"eps_abs": ABS, "eps_rel": REL, "eps_duality_gap_abs": ABS,
             "eps_duality_gap_rel": REL},
    "proxqp": {"eps_abs": ABS, "eps_rel": REL},
    "qpalm": {"eps_abs": ABS, "eps_rel": REL},
    "quadprog": {},
    "qpoases": {},
    "qtqp": {"atol": ABS, "rtol": REL},
    "scs": {"eps_abs": ABS, "eps_rel": REL},
    "sip": {"eps_abs": ABS, "eps_rel": REL},
}
ITERATION_SETTINGS: dict[str, str] = {
    "clarabel": "max_iter", "cvxopt": "maxiters", "daqp": "iter_limit", "ecos": "max_iters",
    "hpipm": "iter_max", "hpipm-casadi": "iter_max", "osqp": "max_iter", "piqp": "max_iter",
    "proxqp": "max_iter", "qpalm": "max_iter", "qpoases": "nWSR", "scs": "max_iters",
}
"""Each solver's cap on iterations per solve (what ``iter=B`` sets; for the active-set
methods, DAQP and qpOASES, working-set changes); a solver missing here has no budget to
set and refuses the budget ladder."""
BUDGET_UNITS: dict[str, str] = {
    "proxqp": "outer (augmented-Lagrangian) iterations, each of which runs inner Newton "
              "iterations (up to its max_iter_in, 1500); its iteration count is of the inner "
              "ones (a small QP made 6, 13 and 29 of them at max_iter 1, 2 and 5)",
}
"""Where a solver's cap (:data:`ITERATION_SETTINGS`) counts other iterations than the ones
it reports, what it counts; everywhere else the budget caps the counted iterations."""
TOLERANCE_PREFIX, BUDGET_PREFIX = "tol=", "iter="
MAX_BUDGET = 1_000_000
"""The largest iteration budget: far past any solver's default limit (OSQP's is 4000)."""


def tolerance_profile(tol: float) -> str:
    """The profile that asks for tolerance ``tol`` (``tol=1e-06``); 0 < ``tol`` < 1."""
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and 0 < tol < 1):
        raise ConfigError(f"a tolerance must be a finite number above 0 and below 1, got {tol}")
    return f"{TOLERANCE_PREFIX}{tol:.6g}" if float(f"{tol:.6g}") == tol else \
        f"{TOLERANCE_PREFIX}{tol!r}"


def budget_profile(budget: int) -> str:
    """The profile that caps iterations per solve at ``budget`` (``iter=20``)."""
    if isinstance(budget, bool) or not isinstance(budget, int) or \
            not 1 <= budget <= MAX_BUDGET:
        raise ConfigError(f"an iteration budget must be a whole number from 1 to "
                          f"{MAX_BUDGET}, got {budget!r}")
    return f"{BUDGET_PREFIX}{budget}"


def parametrised(profile: str) -> tuple[str, float] | None:
    """``("tol", T)`` or ``("iter", B)`` for a parametrised profile, None for a named one.

    Raises
    ------
    ConfigError
        For a name that is neither a profile nor the spelling of a valid parametrised one.

    """
    if profile in PROFILE_TOL:
        return None
    text = profile.partition("=")[2]
    try:
        if profile.startswith(TOLERANCE_PREFIX) and tolerance_profile(float(text)) == profile:
            return "tol", float(text)
        if profile.startswith(BUDGET_PREFIX) and budget_profile(int(text)) == profile:
            return "iter", int(text)
    except ValueError:  # not a number, or out of range (ConfigError is a ValueError)
        pass
    raise ConfigError(f"unknown profile '{profile}' (choose from {', '.join(PROFILES)}, "
                      f"or {TOLERANCE_PREFIX}T, {BUDGET_PREFIX}B as spelled by qpbench)")


def accept_tolerance(profile: str) -> float:
    """The share of its own scale by which a row or variable may be off under ``profile``."""
    param = parametrised(profile)
    if param is not None:
        return param[1] if param[0] == "tol" else DEFAULT_ACCEPT
    tol = PROFILE_TOL[profile]
    return DEFAULT_ACCEPT if tol is None else tol


def check_profile(profile: str) -> None:
    """Raise :class:`ConfigError` for a profile name that does not exist."""
    parametrised(profile)


def profile_settings(solver: str, profile: str) -> dict[str, Any]:
    """The settings of qpsolvers' ``solver`` that realise ``profile``.

    Raises
    ------
    ConfigError
        For an unknown profile, or a tolerance profile the solver has no settings for.

    """
    param = parametrised(profile)
    if param is not None and param[0] == "iter":
        return _budget_settings(solver, int(param[1]))
    tol = PROFILE_TOL[profile] if param is None else param[1]
    if tol is None:
        return {}
    table = TOLERANCE_SETTINGS.get(solver)
    if table is None:
        raise Unsupported(f"{solver} has no tolerance settings in the profile table: "
                          f"profile '{profile}' is unsupported (use 'default')")
    return {name: tol if kind == ABS else 0.0 for name, kind in table.items()}


def _budget_settings(solver: str, budget: int) -> dict[str, Any]:
    """The iteration limit of ``solver`` set to ``budget``, its tolerances its own."""
    name = ITERATION_SETTINGS.get(solver)
    if name is None:
        raise Unsupported(f"{solver} has no iteration limit in the profile table: an "
                          f"iteration budget is unsupported")
    return {name: budget}
