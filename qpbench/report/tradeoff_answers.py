"""The tradeoff's answers, read from its results: how loose, how few iterations, at what cost.

A point is *sufficient* when its case ended ``ok`` with every lap flown and completed, its
last lap at most :data:`LAP_MARGIN` slower than the exact reference's last lap (same
constraint form; one reference serves every QP form, which pose one problem), and no lap
more than :data:`TUBE_MARGIN_M` farther outside the tube than the reference's farthest.
The loosest
sufficient tolerance is the loosest rung at which that point and every tighter one are
sufficient; the smallest sufficient budget is the smallest at which that point and every
larger one are: an answer that holds from there on, not a lucky rung.

A solver's cost per iteration is fitted to its points' medians (call time against
iterations, a straight line: a fixed cost per call and one per iteration), which turns the
20 Hz sampling period into the iterations it affords per step.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, TypeGuard

import numpy as np

from qpbench.results.budget_rule import closed_loop_ms as call
from qpbench.results.laps import excursion
from qpbench.results.laps import flown_last_lap as last_lap

LAP_MARGIN = 0.01
"""Largest share by which a sufficient point's last lap may be slower than the reference's.

One-sided: a faster lap is no loss. LMPC's minimiser is not unique, so exact solvers learn
laps a few per cent apart (docs/measurements.md, Thirty laps per solver and form), and an
exact active-set solver's faster lap
judged against an interior-point reference is a difference of optimal vertices, not of
accuracy; what a loose answer could gain by cutting the tube, the tube margin judges."""
TUBE_MARGIN_M = 0.1
"""Farthest a sufficient point's drone may go outside the tube beyond the reference's own
largest excursion, in metres (the safe form's reference never leaves the tube, so there it
is 0.1 m outside; the paper form's exact laps leave it by up to 2 m, by design)."""
EXACT_FAILED_SHARE = 0.01
"""Most solves of a point that may fail the harness's check for it to count as exact."""
PERIOD_MS = 50.0
"""The sampling period: 20 Hz."""

Entry = dict[str, Any]


def sufficient(entry: Entry, reference: float | None, laps: int,
               reference_outside: float = 0.0) -> bool:
    """Whether a point keeps the closed loop within the margins of the reference.

    Its last lap at most :data:`LAP_MARGIN` slower than the reference's, and no lap more than
    :data:`TUBE_MARGIN_M` farther outside the tube than the reference's farthest.
    """
    lap = last_lap(entry, laps)
    if lap is None or reference is None:
        return False
    return (lap - reference <= LAP_MARGIN * reference
            and excursion(entry) <= reference_outside + TUBE_MARGIN_M)


def frontier(points: Iterable[tuple[float, bool]], strict_small: bool) -> float | None:
    """The rung from which every rung on the strict side is sufficient.

    ``points`` are ``(rung, sufficient)``; the strict side is the smaller rungs with
    ``strict_small`` (tolerances), the larger ones without (budgets). None when the
    strictest rung is not sufficient.
    """
    ordered = sorted(points, key=lambda p: p[0], reverse=not strict_small)
    found = None
    for rung, ok in ordered:  # strictest first
        if not ok:
            break
        found = rung
    return found


@dataclass(frozen=True)
class IterationCost:
    """A solver's call time as a fixed cost plus one per iteration, fitted to medians."""

    fixed_ms: float
    per_iteration_ms: float

    def affordable(self, period_ms: float = PERIOD_MS) -> int | None:
        """How many iterations fit in one period; None when not even one does."""
        if not self.per_iteration_ms > 0:
            return None
        n = math.floor((period_ms - self.fixed_ms) / self.per_iteration_ms)
        return n if n >= 1 else None


def iteration_cost(entries: list[Entry]) -> IterationCost | None:
    """The fit over a solver's points (each its median iterations and median call)."""
    pairs = [(e["solves"]["iterations"].get("median"), call(e, "median")) for e in entries]
    pairs = [(float(i), float(c)) for i, c in pairs if i and c is not None and i > 0]
    if not pairs:
        return None
    its, ms = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    if len(set(its)) >= 2:
        slope, fixed = np.polyfit(its, ms, 1)
        if slope > 0:
            return IterationCost(max(float(fixed), 0.0), float(slope))
    return IterationCost(0.0, float(np.median(ms / its)))


@dataclass(frozen=True)
class Group:
    """One solver's points on one constraint form and QP form, with their reference."""

    solver: str
    constraints: str
    form: str
    reference: float | None
    points: list[Entry]
    laps: int
    reference_outside: float = 0.0
    """The reference's farthest excursion outside the tube, in metres."""
    reference_flown: bool = True
    """Whether the reference's point is in the files (a reference flown may have failed)."""
    planned: dict[str, int] | None = None
    """The rungs the grid flies on each ladder (0: the solver has no such ladder, or the grid
    flies none of it, ``--ladders``); None in files that do not say."""
    ends: dict[str, float] | None = None
    """Each ladder's decisive rung, the grid's tightest tolerance and largest budget: every
    answer needs it sufficient, so where it is flown and is not, the answer is none, whatever
    the rungs not flown yet; None in files whose grid does not say."""

    def axis(self, name: str) -> list[Entry]:
        """The group's points of one ladder, in ladder order."""
        return sorted((e for e in self.points if e["params"]["axis"] == name),
                      key=lambda e: e["params"]["value"])

    def at(self, name: str, rung: float | None) -> Entry | None:
        """The point of ladder ``name`` at ``rung``."""
        return next((e for e in self.axis(name) if e["params"]["value"] == rung), None)

    def unanswered(self, name: str) -> str | None:
        """Why ladder ``name`` has no answer yet (not flown, or not all its rungs), else None."""
        want = None if self.planned is None else self.planned.get(name)
        if want == 0:
            return "no such ladder in the grid"
        short = self.unflown(name)
        return None if short is None or self.settled(name) else short

    def unflown(self, name: str) -> str | None:
        """``k of n rungs flown`` while ladder ``name`` has rungs not flown, else None."""
        want = None if self.planned is None else self.planned.get(name)
        have = len(self.axis(name))
        return f"{have} of {want} rungs flown" if want is not None and have < want else None

    def settled(self, name: str) -> bool:
        """Whether ladder ``name``'s answer is none whatever is not flown yet (:attr:`ends`)."""
        end = None if self.ends is None else self.ends.get(name)
        point = None if end is None else self.at(name, end)
        return point is not None and not sufficient(point, self.reference, self.laps,
                                                    self.reference_outside)

    def answer(self, name: str, reference: float | None = None) -> float | None:
        """The loosest sufficient tolerance, or the smallest sufficient budget.

        Judged against the reference's last lap, or against ``reference`` where given.
        """
        lap = self.reference if reference is None else reference
        marks = [(e["params"]["value"], sufficient(e, lap, self.laps, self.reference_outside))
                 for e in self.axis(name)]
        return frontier(marks, strict_small=name == "tolerance")

    def other_optimum(self) -> tuple[Entry, float] | None:
        """The tightest tolerance's point and lap where it is exact but learns other laps.

        That is: the tolerance ladder has no answer, yet its tightest rung (the grid's
        decisive one) flew every lap with at most :data:`EXACT_FAILED_SHARE` of its solves
        failed, inside the tube margin, and more than :data:`LAP_MARGIN` slower than the
        reference. LMPC's minimiser is not unique, so an exact solve that picks another
        optimal vertex (an active-set method against the interior-point reference) learns
        other laps: the closed loop differs, the accuracy does not.
        """
        end = None if self.ends is None else self.ends.get("tolerance")
        point = None if end is None else self.at("tolerance", end)
        lap = last_lap(point, self.laps)
        if point is None or lap is None or self.reference is None or \
                self.answer("tolerance") is not None:
            return None
        solves = point["solves"]
        exact = solves["failed"] <= EXACT_FAILED_SHARE * max(solves["count"], 1)
        inside = excursion(point) <= self.reference_outside + TUBE_MARGIN_M
        return (point, lap) if exact and inside else None


def groups(doc: dict[str, Any]) -> list[Group]:
    """The tradeoff's points grouped per solver, constraint form and QP form."""
    laps = int(doc["meta"]["tradeoff"]["spec"]["laps"])
    cases = [c for c in doc["cases"] if isinstance(c.get("params"), dict)
             and "axis" in c["params"] and (c["solver"] or c["params"]["axis"] == "lqr")]
    refs = {c["constraints"]: c  # one per constraint form, any QP form
            for c in cases if c["params"]["axis"] == "reference"}
    rungs = doc["meta"]["tradeoff"].get("rungs")
    planned = _planned(rungs)
    found: dict[tuple[str, str, str], list[Entry]] = {key: [] for key in planned or {}}
    for c in cases:
        if c["params"]["axis"] in ("tolerance", "budget") and c["params"]["value"] is not None:
            found.setdefault((c["solver"], c["constraints"], c["params"]["form"]), []).append(c)
    ends = _ends(doc["meta"]["tradeoff"]["spec"])
    return [Group(s, k, f, last_lap(refs.get(k), laps), pts, laps,
                  excursion(refs[k]) if k in refs else 0.0, k in refs,
                  None if planned is None else planned.get((s, k, f)), ends)
            for (s, k, f), pts in sorted(found.items())]


def _ends(spec: dict[str, Any]) -> dict[str, float] | None:
    """The grid's tightest tolerance and largest budget; None where its ladders are odd."""
    tolerances, budgets = (spec.get(key) for key in ("tolerances", "budgets"))
    if not (_numbers(tolerances) and _numbers(budgets)):
        return None
    return {"tolerance": float(min(tolerances)), "budget": float(max(budgets))}


def _numbers(values: Any) -> TypeGuard[list[float]]:
    """Whether ``values`` is a list of one number or more (no booleans)."""
    return isinstance(values, list) and bool(values) and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)


def _planned(rungs: Any) -> dict[tuple[str, str, str], dict[str, int]] | None:
    """The grid's rungs per group, from ``meta.tradeoff.rungs``; None where absent or odd."""
    if not isinstance(rungs, dict):
        return None
    planned = {}
    for key, counts in rungs.items():
        parts = key.split("/") if isinstance(key, str) else []
        if len(parts) != 3 or not isinstance(counts, dict) or not all(
                isinstance(counts.get(a), int) and not isinstance(counts.get(a), bool)
                and counts[a] >= 0 for a in ("tolerance", "budget")):
            return None
        planned[(parts[0], parts[1], parts[2])] = {a: counts[a] for a in ("tolerance", "budget")}
    return planned
