"""The budget map's ``report.md``, from its files only: the answers, why the gap, a figure.

The answers (:mod:`.budget_answers`) come first, one row per solver, QP form and constraint
form, with their gap to the time-optimal lap (``optimal.npz`` in the map's directory, of
the map's track) where there is one; then which knob moved the lap most, the figure
(:mod:`.budget_figure`) and every point. Call times are this machine's and say so, with
the timing the verdicts take (closed loop, or best-of-repeats replay) and why.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from qpbench.errors import ResultsError
from qpbench.report.budget_answers import (
    Answer,
    answers,
    config,
    gap_percent,
    knob_effects,
)
from qpbench.report.budget_figure import lap_vs_p99
from qpbench.results.budget_rule import FAILED_SHARE, IN_TUBE_M, closed_loop_ms, why_not_counted
from qpbench.results.files import atomic_write, load_results
from qpbench.results.laps import excursion, flown_last_lap
from qpbench.results.optimal_file import FILE_NAME, read_optimal
from qpbench.results.plant_record import plant_difference, plant_record
from qpbench.results.schema import Bool, MapOf, Num, Obj, SchemaError, Str, check
from qpbench.untrusted import shown

_WHOLE = Num(whole=True, minimum=1)
BUDGET = Obj({"spec": Obj({"laps": _WHOLE, "track": Str(), "budget_ms": Num(minimum=0)}),
              "points": Num(whole=True, minimum=0), "ran_on": Str(), "parallel_load": Bool()},
             {"timing": Obj({"source": Str(), "why": Str()})})
"""What the report reads of the metadata's ``budget`` entry."""
_MS = Num(null=True, minimum=0)
REPLAYS = MapOf(Obj({}, {"best_call_ms": Obj({}, {"p99": _MS, "max": _MS}),
                         "warning": Str(null=True)}))
"""What the report reads of each point's replay (``meta.budget.replays``)."""
POINT = Obj({"horizon": _WHOLE, "safe_set_points": _WHOLE, "safe_set_laps": _WHOLE},
            {"form": Str()})
"""What the report reads of a point's ``params``."""
FIGURE = "figures/budget_lap_p99.png"


def is_budget(out: Path) -> bool:
    """Whether the results in ``out`` are a budget map's."""
    return "budget" in load_results(out)["meta"]


def optimal_laps(out: Path, track: str) -> dict[float, dict[str, Any]]:
    """The time-optimal laps in ``out`` of ``track`` and the affine model, by tube margin (m).

    A budget map flies the paper's affine model: a lap of another plant is no floor of its
    laps. ``optimal.npz`` without a ``tube_margin_m`` is the true tube's (margin 0).
    """
    path = out / FILE_NAME
    if not path.is_file():
        return {}
    meta, _ = read_optimal(path)
    if meta.get("track") != track or plant_difference(meta["plant"], plant_record(None, "")):
        return {}
    return {float(meta.get("tube_margin_m") or 0.0): meta}


def write_budget_report(out: Path) -> Path:
    """Write ``out/report.md`` and its figure from the budget map's results in ``out``."""
    doc = load_results(out)
    if "budget" not in doc["meta"]:
        raise ResultsError(f"{shown(out)} holds no budget map's results")
    try:
        check(doc["meta"]["budget"], BUDGET, "meta.budget")
        check(doc["meta"]["budget"].get("replays") or {}, REPLAYS, "meta.budget.replays")
        for number, case in enumerate(doc["cases"]):
            if case.get("solver"):
                check(case.get("params"), POINT, f"cases[{number}].params")
    except SchemaError as exc:
        raise ResultsError(f"{shown(out / 'results.json')} is damaged: {exc}") from exc
    info = doc["meta"]["budget"]
    spec, cases = info["spec"], [c for c in doc["cases"] if c.get("solver")]
    source = (info.get("timing") or {}).get("source", "closed loop")
    replays = info.get("replays") or {}
    found = answers(cases, spec["laps"], spec["budget_ms"], source, replays)
    optimal = optimal_laps(out, spec["track"])
    (out / "figures").mkdir(exist_ok=True)
    floors = {f"time-optimal lap ({m:g} m inside the tube)": o["lap_time_s"]
              for m, o in optimal.items()}
    lap_vs_p99(cases, spec["laps"], spec["budget_ms"], source, replays, floors, out / FIGURE)
    lines = (_head(doc) + answer_lines(found, optimal, spec["budget_ms"], source)
             + replay_warnings(found, replays)
             + knob_lines(cases, spec["laps"])
             + ["## Figure", "", f"![Last lap against p99 call time]({FIGURE})", ""]
             + point_lines(cases, spec["laps"], replays))
    path = out / "report.md"
    atomic_write(path, ("\n".join(lines) + "\n").encode())
    return path


def _head(doc: dict[str, Any]) -> list[str]:
    meta, info = doc["meta"], doc["meta"]["budget"]
    spec, timing = info["spec"], info.get("timing") or {}
    done = sum(1 for c in doc["cases"] if c.get("solver"))
    load = info.get("load_average")
    loaded = "" if load is None else f", load average {load:.2f} as the grid began"
    return ["# qpbench budget", "", f"`{' '.join(meta['command'])}`", "",
            f"{done} of {info['points']} points finished, on track `{spec['track']}`, "
            f"{spec['laps']} LMPC laps each, budget **{spec['budget_ms']:g} ms** a call, run "
            f"on {info['ran_on']} ({meta['machine']['cpu']}, {meta['machine']['cores']} "
            f"cores{loaded}).", "",
            f"**Call times are measured on this machine** and hold for it alone. The verdicts "
            f"take the **{timing.get('source', 'closed loop')}** timing: "
            f"{timing.get('why', 'not recorded')}.", "",
            f"A point counts when it flew all its laps, none more than {IN_TUBE_M} m outside "
            f"the tube, with at most {FAILED_SHARE:.0%} of its solves failed; it fits the "
            "budget when its p99 and its largest call are both within it.", ""]


def answer_lines(found: list[Answer], optimal: dict[float, dict[str, Any]], budget_ms: float,
                 source: str) -> list[str]:
    """The answers' table, with each gap to the optimal lap of the form's tube margin."""
    lines = [f"## The best lap inside {budget_ms:g} ms a call", "",
             f"| solver | QP form | constraints | last lap (s) | configuration | p99 / max, "
             f"ms ({source}) | closed-loop p99 / max, ms | gap to the time-optimal lap |",
             "|---|---|---|---|---|---|---|---|"]
    notes: list[str] = []
    for a in found:
        if a.entry is None or a.timing is None or a.lap_s is None:
            lines.append(f"| {a.solver} | {a.form} | {a.constraints} | none | {a.why_none} "
                         "| | | |")
            continue
        closed = a.closed_loop
        cl = "-" if closed is None else f"{_ms(closed.p99_ms)} / {_ms(closed.max_ms)}"
        gap, note = _gap(a, optimal)
        notes += [note] if note and note not in notes else []
        lines.append(f"| {a.solver} | {a.form} | {a.constraints} | **{a.lap_s:.2f}** | "
                     f"{config(a.entry)} | {_ms(a.timing.p99_ms)} / {_ms(a.timing.max_ms)} | "
                     f"{cl} | {gap} |")
    if not optimal:
        notes.append(f"No {FILE_NAME} of this track in the directory (`qpbench optimal`, or "
                     "`--optimal FILE`): no gap to the time-optimal lap.")
    return lines + [""] + [*notes, ""] if notes else lines + [""]


def replay_warnings(found: list[Answer], replays: dict[str, Any]) -> list[str]:
    """The answers whose replays warn that their repeats differed (the machine was noisy).

    And those of a form that is not the sparse one: a replay times the backend call alone,
    without the form's own work (condensing, expanding) that the closed loop's step adds.
    """
    lines = []
    for a in found:
        if a.entry is not None and a.form != "sparse" and a.entry["id"] in replays:
            form_p99 = ((a.entry["solves"].get("form_ms") or {}).get("p99"))
            shown = "" if form_p99 is None else f" (its closed-loop p99 {form_p99:.2f} ms)"
            lines.append(f"- {a.solver}/{a.form}/{a.constraints}: the replay times the backend "
                         f"call alone, not the {a.form} form's own work per step{shown}.")
        warning = None if a.entry is None else (replays.get(a.entry["id"]) or {}).get("warning")
        if warning:
            lines.append(f"- {a.solver}/{a.form}/{a.constraints}: the replay's {warning}; "
                         "its best-of-repeats calls are the figures the load moved least, "
                         "not a quiet machine's.")
    return [*lines, ""] if lines else []


def _gap(a: Answer, optimal: dict[float, dict[str, Any]]) -> tuple[str, str | None]:
    """The answer's gap in per cent to the optimal lap of its form's margin, and a caveat."""
    if not optimal or a.entry is None or a.lap_s is None:
        return "-", None
    margin = float(a.entry.get("margin_m") or 0.0)
    if margin in optimal:
        best = optimal[margin]["lap_time_s"]
        return f"{gap_percent(a.lap_s, best):+.1f} % (of {best:.2f} s)", None
    nearest = min(optimal, key=lambda m: abs(m - margin))
    best = optimal[nearest]["lap_time_s"]
    return (f"{gap_percent(a.lap_s, best):+.1f} % (of {best:.2f} s, {nearest:g} m margin)",
            f"The {a.constraints} form flies {margin:g} m inside the tube, and the time-optimal "
            f"lap here is that of a {nearest:g} m margin: its floor is not the form's own, "
            "so the gap is overstated where the form's margin is larger.")


def knob_lines(cases: list[dict[str, Any]], laps: int) -> list[str]:
    """Which knob moved the last lap most, from the grid's own points."""
    effects = knob_effects(cases, laps)
    if not effects:
        return ["## Why the gap", "", "No two counted points differ in one knob alone.", ""]
    top = effects[0]
    lines = ["## Why the gap", "",
             f"The knob that moved the last lap most here: **{top.knob}**, by up to "
             f"{top.largest_s:.2f} s (median {top.median_s:.2f} s over {top.comparisons} "
             f"comparisons; the fastest lap of the largest spread at {top.fastest_value}).",
             "", "| knob | largest spread (s) | median (s) | comparisons |", "|---|---|---|---|"]
    lines += [f"| {e.knob} | {e.largest_s:.2f} | {e.median_s:.2f} | {e.comparisons} |"
              for e in effects]
    return [*lines, "", "A spread is the range of last laps over the knob's values among "
            "counted points that differ in that knob alone; for the laps flown, the lap "
            "halfway against the last.", "", *uncounted_lines(cases, laps)]


def uncounted_lines(cases: list[dict[str, Any]], laps: int) -> list[str]:
    """The configurations whose points do not count, per solver and form: left out above."""
    out: dict[str, list[str]] = {}
    for c in cases:
        why = why_not_counted(c, laps)
        if why is not None:
            key = f"{c['solver']}/{c.get('form') or 'sparse'}/{c['constraints']}"
            out.setdefault(key, []).append(f"{config(c)} ({_short(why)})")
    if not out:
        return []
    lines = ["Points that do not count, left out of the spreads:", ""]
    lines += [f"- {key}: {'; '.join(items)}" for key, items in out.items()]
    return [*lines, ""]


def _short(why: str) -> str:
    return why if len(why) <= 80 else why[:77] + "..."


def point_lines(cases: list[dict[str, Any]], laps: int, replays: dict[str, Any]) -> list[str]:
    """Every point: its last lap, excursion, failures and call times, and why it counts not."""
    lines = ["## Every point", "",
             "| point | last lap (s) | outside (m) | failed | p99 / max, ms | replay p99 / max, "
             "ms | counts |", "|---|---|---|---|---|---|---|"]
    for c in cases:
        lap = flown_last_lap(c, laps)
        best = (replays.get(c["id"]) or {}).get("best_call_ms") or {}
        replayed = f"{_ms(best.get('p99'))} / {_ms(best.get('max'))}" if best else "-"
        lines.append(f"| {c['id']} | {'-' if lap is None else f'{lap:.2f}'} | "
                     f"{excursion(c):.3f} | {c['solves']['failed']} / {c['solves']['count']} "
                     f"| {_ms(closed_loop_ms(c, 'p99'))} / {_ms(closed_loop_ms(c, 'max'))} | "
                     f"{replayed} | {why_not_counted(c, laps) or 'yes'} |")
    return [*lines, ""]


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"
