"""The solver-choice report: every solver in every ranking, why each is out, the trade-offs.

Within each group of cases that fly the same controller with the same track constraints,
a case is *eligible* when its case ran to its end, at least 99 % of its solves passed the
harness's rule (:mod:`qpbench.measure.acceptance`) and its last lap is no more than 2 %
slower than the group's best last lap. Every case of the group is listed, eligible or
not, with the criterion it missed and the figure that missed it, and with ratios to the
best of the group (1.0 = best, as qpbenchmark reports them). The picks are labelled for
what they rank (*fastest eligible*, *most accurate eligible*), the real-time verdict is
one against the budget (:mod:`.realtime`), and each other case's trade-off against the
fastest eligible one is said in words.

Timing differences smaller than the tie margin are called a tie; the margin is the
largest spread between the medians of the replay's repeats (:func:`tie_margin`): a run
whose replay made one repeat measured no spread, and says so.
"""

from __future__ import annotations

from typing import Any

from qpbench.report import realtime
from qpbench.report.eligibility import (
    EXCURSION_NOTED_M,
    LAP_SLACK,
    SUCCESS_NEEDED,
    Case,
    call_ms,
    excursion,
    last_lap,
    main_reason,
    success_rate,
    why_out,
)
from qpbench.report.evidence import build_notes
from qpbench.report.verdict import in_short

__all__ = ["call_ms", "recommend", "success_rate", "tie_margin", "trade_offs"]

def tie_margin(replays: list[dict[str, Any]]) -> tuple[float | None, str]:
    """The tie margin from the replays' repeat spreads, and a sentence on where it came from.

    The margin is the largest ``max / min - 1`` of a combination's repeat medians, over the
    replays that made more than one repeat; None when no replay did.
    """
    spreads = [e["repeat_spread"] for r in replays for e in r["entries"]
               if e["status"] == "ok" and e.get("repeats", 1) > 1
               and isinstance(e.get("repeat_spread"), (int, float))]
    if not spreads:
        return None, ("The replay made one repeat, so this run measured no timing spread: no "
                      "timing difference below is shown to be more than noise (replay with "
                      "`--repeats 3` to measure it).")
    margin = max(spreads)
    repeats = max(e.get("repeats", 1) for r in replays for e in r["entries"])
    return margin, (f"Tie margin {margin:.1%}: the largest spread between the medians of "
                    f"{repeats} interleaved repeats of the same QPs; call times closer than "
                    "that are a tie.")


def _ratio(value: float, best: float) -> str:
    if not (best > 0 and value < float("inf")):
        return "-"
    return f"{value / best:.2f}"


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and value != value) \
            or value == float("inf"):
        return "-"
    return format(value, spec)


def _gap(case: Case) -> float | None:
    value = (case["solves"].get("gap_steps") or {}).get("median")
    return float(value) if isinstance(value, (int, float)) else None


def _table(group: list[Case], best_lap: float | None, accuracy: dict[str, float]) -> list[str]:
    """Every case of the group, with its figures, their ratios to the best, and why it is out."""
    best_call = min(call_ms(c, "median") for c in group)
    lines = ["| case | eligible | median call ms (x best) | p99 ms | last lap s (x best) | "
             "max out m | accepted % | gap median, steps | residual median | why out |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(group, key=lambda c: call_ms(c, "median")):
        lap, why = last_lap(c), why_out(c, best_lap)
        lines.append(
            f"| {c['id']} | {'yes' if why is None else 'no'} | "
            f"{_fmt(call_ms(c, 'median'), '.2f')} ({_ratio(call_ms(c, 'median'), best_call)}) | "
            f"{_fmt(call_ms(c, 'p99'), '.2f')} | {_fmt(lap, '.2f')} "
            f"({_ratio(lap or float('inf'), best_lap or 0.0)}) | {excursion(c):.3f} | "
            f"{100 * success_rate(c):.1f} | {_fmt(_gap(c), '.3g')} | "
            f"{_fmt(accuracy.get(c['id']), '.1e')} | {why or ''} |")
    return lines


def recommend(cases: list[Case], accuracy: dict[str, float], meta: dict[str, Any],
              calls: dict[str, Any] | None = None,
              replays: list[dict[str, Any]] | None = None) -> list[str]:
    """The Markdown lines of the solver-choice section."""
    margin, margin_text = tie_margin(replays or [])
    lines = ["## Which solver for this problem", "",
             f"Eligible: the case ran to its end, at least {SUCCESS_NEEDED:.0%} of its solves "
             f"passed the harness's rule, and its last lap is at most {LAP_SLACK:.0%} slower "
             "than the best of its group. Every case is listed; ratios are to the best of "
             "the group (1.0 = best). A call's time is the solver's whole share of a step: "
             "on the condensed and stage-wise forms it includes the form's work (condensing "
             "the step, expanding the answer), which a deployed controller pays too.", "",
             margin_text, ""]
    groups: dict[tuple[str, str], list[Case]] = {}
    for c in cases:
        if c["controller"] != "lqr" and c["solves"]["count"]:
            groups.setdefault((c["controller"], c["constraints"]), []).append(c)
    by_name = sorted(groups.items(), key=lambda item: tuple(map(str, item[0])), reverse=True)
    for (controller, form), group in by_name:  # a form is None in a damaged file
        evidence = _replayed(replays or [], controller, form)
        lines += _group(controller, form, group, accuracy, calls or {}, margin, evidence)
    versions = ", ".join(f"{k} {v}" for k, v in meta.get("solver_versions", {}).items())
    machine = meta["machine"]
    lines += [f"Caveats: one run on {machine['cpu']} ({machine['cores']} cores, shared); in "
              "the closed loop each solver solves its own QPs; the figures hold for these "
              f"versions ({versions}) and this problem family (sparse, N = 30, a few hundred "
              "variables). See the known limitations below.", "",
              *[line for note in build_notes(meta) for line in (note, "")]]
    return lines


def _replayed(replays: list[dict[str, Any]], controller: str,
              form: str) -> dict[str, str]:
    """Per ``solver/mode/profile``, its open-loop suboptimality in words, for one group."""
    for r in replays:
        trace = r["meta"].get("trace", {})
        if trace.get("controller") != controller or trace.get("constraints") != form:
            continue
        steps = r["meta"].get("step_cost") is not None
        words = {}
        for e in r["entries"]:
            sub = (e.get("suboptimality") or {}).get("median") if e["status"] == "ok" else None
            if isinstance(sub, (int, float)) and sub == sub:
                words[e["id"]] = (f"on the replayed QPs its answers sit a median {sub:.3g} "
                                  "steps of lap time above the optimum" if steps else
                                  f"on the replayed QPs its objective is a median {sub:.1e} "
                                  "(relative) above the optimum")
        return words
    return {}


def _group(controller: str, form: str, group: list[Case], accuracy: dict[str, float],
           calls: dict[str, Any], margin: float | None,
           evidence: dict[str, str]) -> list[str]:
    laps = [t for t in map(last_lap, group) if t is not None]
    best_lap = min(laps) if laps else None
    lines = [f"### {controller.upper()}, `{form}` constraints", ""]
    lines += _table(group, best_lap, accuracy) + [""]
    eligible = [c for c in group if why_out(c, best_lap) is None]
    lines += _picks(eligible, accuracy)
    lines += [realtime.group_verdict(group, calls)]
    anchor = min(eligible, key=lambda c: call_ms(c, "median")) if eligible else None
    lines += trade_offs(group, anchor, margin, evidence)
    return lines + [in_short(group, accuracy), ""]


def _picks(eligible: list[Case], accuracy: dict[str, float]) -> list[str]:
    if not eligible:
        return ["- **No case is eligible**: each misses a criterion, named in the table."]

    def acc(c: Case) -> float:
        value = accuracy.get(c["id"], float("nan"))
        return value if value == value else float("inf")

    f = min(eligible, key=lambda c: call_ms(c, "median"))
    a = min(eligible, key=acc)
    lines = [f"- **Fastest eligible: {f['id']}**, median call {call_ms(f, 'median'):.2f} ms "
             f"{realtime.load_words(f)} (last lap {last_lap(f):.2f} s).",
             f"- **Most accurate eligible: {a['id']}**, median residual {_fmt(acc(a), '.1e')}."]
    worst = max(excursion(c) for c in eligible)
    if worst > EXCURSION_NOTED_M:
        lines += [f"- These laps leave the tube by up to {worst:.2f} m: their lap times "
                  "are bought with excursions (see the `safe` form)."]
    return lines


def trade_offs(group: list[Case], anchor: Case | None, margin: float | None,
               evidence: dict[str, str] | None = None) -> list[str]:
    """Each other case against ``anchor`` (the fastest eligible) in one sentence each.

    ``evidence`` holds, per ``solver/mode/profile``, what the replay says of its answers.
    """
    if anchor is None:
        anchor = min((c for c in group if last_lap(c) is not None),
                     key=lambda c: last_lap(c) or 0.0, default=None)
    if anchor is None:
        return []
    return [f"- {_trade_off(c, anchor, margin, evidence or {})}" for c in group
            if c is not anchor]


def _speed_words(case: Case, anchor: Case, margin: float | None) -> str:
    mine, theirs = call_ms(case, "median"), call_ms(anchor, "median")
    if not (mine > 0 and theirs > 0 and mine < float("inf") and theirs < float("inf")):
        return "has no call time to compare"
    ratio = theirs / mine
    size = max(ratio, 1 / ratio) - 1
    figures = (f"(median {mine:.2f} ms against {theirs:.2f} ms"
               f"{_loads_apart(case, anchor)})")
    if margin is not None and size <= margin:
        return f"ties on call time within the {margin:.0%} margin {figures}"
    if ratio >= 1:
        return f"is {ratio:.1f}x faster per call {figures}"
    return f"is {1 / ratio:.1f}x slower per call {figures}"


def _loads_apart(case: Case, anchor: Case) -> str:
    """The two cases' loads where they were not measured under the same one."""
    mine, theirs = realtime.load_words(case), realtime.load_words(anchor)
    return "" if mine == theirs else f"; {mine} and {theirs.removeprefix('at ')}"


def _trade_off(case: Case, anchor: Case, margin: float | None,
               evidence: dict[str, str]) -> str:
    """One case's trade-off against the anchor, in words."""
    parts = []
    rate = success_rate(case)
    if rate < SUCCESS_NEEDED:
        parts.append(f"{rate:.1%} of its answers pass the harness's rule{main_reason(case)}")
    replayed = evidence.get(f"{case['solver']}/{case['mode']}/{case['profile']}")
    if replayed:
        parts.append(replayed)
    gap = _gap(case)
    if gap is not None and gap > 0:
        parts.append(f"in its own laps its duality gap is a median {gap:.3g} steps")
    lap, ref = last_lap(case), last_lap(anchor)
    if lap is not None and ref is not None and lap != ref:
        parts.append(f"its last lap is {abs(lap - ref):.2f} s "
                     f"{'slower' if lap > ref else 'faster'} ({lap:.2f} s against {ref:.2f} s)")
    elif lap is None:
        parts.append(f"it did not finish ({case['status']})")
    if excursion(case) > EXCURSION_NOTED_M:
        parts.append(f"it leaves the tube by up to {excursion(case):.2f} m")
    tail = "; ".join(parts) if parts else "nothing else differs"
    return (f"{case['solver']} ({case['id']}) {_speed_words(case, anchor, margin)} than "
            f"{anchor['solver']} ({anchor['id']}); {tail}.")
