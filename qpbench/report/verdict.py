"""The solver choice of one group in a sentence or two: which to pick for which priority.

The tables and trade-offs of :mod:`.choice` hold the evidence; this is what a reader who
reads nothing else takes away. Three priorities are answered from the same figures:
speed (the fastest eligible case), accuracy and lap (the most accurate eligible one and
the best last lap) and a hard real-time budget (:mod:`.realtime`). A faster case that is
not eligible is named with the reason it is out, so that a reader who can accept that
reason knows what it would buy.
"""

from __future__ import annotations

from qpbench.report import realtime
from qpbench.report.eligibility import Case, call_ms, last_lap, why_out


def in_short(group: list[Case], accuracy: dict[str, float]) -> str:
    """The group's verdict in words: one Markdown bullet."""
    laps = [t for t in map(last_lap, group) if t is not None]
    best_lap = min(laps) if laps else None
    eligible = [c for c in group if why_out(c, best_lap) is None]
    if not eligible:
        return ("- **In short**: no solver here can be recommended as run: each misses a "
                "criterion named in the table; change the profile or the form, and see "
                "the failures by reason.")
    fast = min(eligible, key=lambda c: call_ms(c, "median"))
    exact = min(eligible, key=lambda c: _accuracy(c, accuracy))
    words = [f"pick **{fast['solver']}**"]
    if len(eligible) == 1:
        words.append("the only eligible solver")
    elif exact is fast:
        words.append("the fastest of the eligible solvers and the most accurate")
    else:
        words.append(f"the fastest eligible; **{exact['solver']}** is the most accurate "
                     f"({call_ms(exact, 'median') / call_ms(fast, 'median'):.1f}x the call "
                     "time)")
    words.append(_budget_words(fast))
    sentence = f"- **In short**: {words[0]}, {words[1]}; {words[2]}."
    return sentence + _faster_but_out(group, fast, best_lap)


def _accuracy(case: Case, accuracy: dict[str, float]) -> float:
    value = accuracy.get(case["id"], float("nan"))
    return value if value == value else float("inf")


def _budget_words(case: Case) -> str:
    budget = realtime.budget_ms(case)
    if realtime.meets(case):
        return f"it met the {budget:g} ms budget on every step ({realtime.load_words(case)})"
    return f"it missed the {budget:g} ms budget: {realtime.verdict(case)}"


def _faster_but_out(group: list[Case], fast: Case, best_lap: float | None) -> str:
    """A sentence on each case faster per call than ``fast`` that is not eligible."""
    faster = [c for c in group if c is not fast
              and call_ms(c, "median") < call_ms(fast, "median")]
    said = [f" {c['solver']} is {call_ms(fast, 'median') / call_ms(c, 'median'):.1f}x "
            f"faster per call but out: {why_out(c, best_lap)}; pick it only where that "
            "is acceptable." for c in faster]
    return "".join(said)
