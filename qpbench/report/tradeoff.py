"""The tradeoff's ``report.md``, from its files only: the answers, every point, three figures.

The answers (:mod:`.tradeoff_answers`) come first, one row per solver and constraint form
(and QP form): the loosest sufficient tolerance and the smallest sufficient budget, what
each costs per step, and what the 20 Hz period buys. Then every point beside the exact
reference (:mod:`.tradeoff_points`), and the figures (:mod:`.tradeoff_figures`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from qpbench.errors import ResultsError
from qpbench.report import tradeoff_figures as figs
from qpbench.report.tradeoff_answers import (
    LAP_MARGIN,
    PERIOD_MS,
    TUBE_MARGIN_M,
    Entry,
    Group,
    call,
    groups,
    iteration_cost,
    last_lap,
)
from qpbench.report.tradeoff_points import ms_text, points_table, rung_text
from qpbench.results.files import atomic_write, load_results
from qpbench.results.schema import Bool, ListOf, MapOf, Num, Obj, SchemaError, Str, check
from qpbench.untrusted import shown

_WHOLE = Num(whole=True, minimum=1)
_POINTS = Num(whole=True, minimum=0)
TRADEOFF = Obj({"spec": Obj({"laps": _WHOLE, "track": Str(), "horizon": _WHOLE,
                             "safe_set_points": _WHOLE, "on_failure": Str()}),
                "points": _POINTS, "ran_on": Str(),
                "parallel_load": Bool(),
                "reference": Obj({"solver": Str(), "profile": Str(), "why": Str()})},
               {"tables": Str(), "budget_units": MapOf(Str()),
                "parts": ListOf(Obj({"command": ListOf(Str()), "points": _POINTS,
                                     "qpbench_commit": Str(null=True),
                                     "start_time": Str(null=True), "ran_on": Str(null=True)},
                                    {"machine": Str()})),
                "across_machines": ListOf(Obj({"id": Str(),
                                               "median_call_ms": MapOf(Num(minimum=0))}))})
"""What the report reads of the metadata's ``tradeoff`` entry (``parts`` and ``tables``: a
merged map's, :mod:`qpbench.run.tradeoff_merge`)."""
POINT = Obj({"axis": Str(), "value": Num(null=True), "form": Str()})
"""What the report reads of a point's ``params`` beyond the sweep's."""


def is_tradeoff(out: Path) -> bool:
    """Whether the results in ``out`` (a directory or its ``results.json``) are a tradeoff's."""
    return "tradeoff" in load_results(out)["meta"]


def write_tradeoff_report(out: Path) -> Path:
    """Write ``out/report.md`` and its figures from the tradeoff's results in ``out``."""
    doc = load_results(out)
    if "tradeoff" not in doc["meta"]:
        raise ResultsError(f"{shown(out)} holds no tradeoff's results")
    try:
        check(doc["meta"]["tradeoff"], TRADEOFF, "meta.tradeoff")
        for number, case in enumerate(doc["cases"]):
            if isinstance(case.get("params"), dict) and "axis" in case["params"]:
                check(case["params"], POINT, f"cases[{number}].params")
    except SchemaError as exc:
        raise ResultsError(f"{shown(out / 'results.json')} is damaged: {exc}") from exc
    gs = groups(doc)
    units = doc["meta"]["tradeoff"].get("budget_units", {})
    across = "across_machines" in doc["meta"]["tradeoff"]
    lines = _head(doc) + answer_table(gs) + other_optima(gs) + _units(units) \
        + _twenty_hertz(gs, units, across) + points_table(doc)
    lines += figs.draw_all(gs, doc, out / "figures", out)
    path = out / "report.md"
    atomic_write(path, ("\n".join(lines) + "\n").encode())
    return path


def _head(doc: dict[str, Any]) -> list[str]:
    meta, info = doc["meta"], doc["meta"]["tradeoff"]
    spec, ref = info["spec"], info["reference"]
    done = sum(1 for c in doc["cases"] if isinstance(c.get("params"), dict))
    lines = ["# qpbench tradeoff", "", f"`{' '.join(meta['command'])}`", "",
             f"{done} of {info['points']} points finished, on track `{spec['track']}`, "
             f"{spec['laps']} LMPC laps each, N = {spec['horizon']}, "
             f"K_SS = {spec['safe_set_points']}, on failure `{spec['on_failure']}`, run on "
             f"{info['ran_on']} ({meta['machine']['cpu']}).",
             "", f"Reference: `{ref['solver']}` at profile `{ref['profile']}`: {ref['why']}.",
             "", f"A point is sufficient when its last lap is at most {LAP_MARGIN:.0%} slower "
             "than the reference's (a faster one is no loss: LMPC's minimiser is not "
             "unique, and exact solvers learn laps apart) and no lap goes more than "
             f"{TUBE_MARGIN_M} m farther outside the "
             "tube than the reference's farthest (0 m in the safe form; the paper form's "
             "soft tube lets even exact laps out); "
             "the loosest sufficient tolerance is the loosest at which every tighter one is "
             "sufficient too, the smallest sufficient budget likewise."]
    return lines + _notes(doc)


def _notes(doc: dict[str, Any]) -> list[str]:
    """The LQR lap, and a warning when the points ran side by side."""
    lines = []
    lqr = next((c for c in doc["cases"] if c["controller"] == "lqr" and c["laps"]), None)
    if lqr is not None:
        lines += ["", "LQR lap (every point's first safe set): "
                  f"{lqr['laps'][0]['lap_time_s']:.2f} s."]
    lines += _parts(doc["meta"]["tradeoff"])
    if doc["meta"]["tradeoff"]["parallel_load"]:
        lines += ["", "**Measured under parallel load**: points ran side by side, so call "
                  "times are not those of a quiet machine; compare them with each other."]
    return lines + [""]


def _parts(info: dict[str, Any]) -> list[str]:
    """A merged map's parts: each one's command, commit, start and points given."""
    if "parts" not in info:
        return []
    lines = ["", f"Merged from {len(info['parts'])} runs (`qpbench merge`; tables: "
             f"{info.get('tables', 'unknown')}):", ""]
    for part in info["parts"]:
        commit = (part["qpbench_commit"] or "unknown")[:7]
        machine = f" of {part['machine']}" if "machine" in part else ""
        lines.append(f"- `{' '.join(part['command'])}`: commit {commit}, begun "
                     f"{part['start_time'] or 'at an unknown time'} on "
                     f"{part['ran_on'] or 'unknown workers'}{machine}, {part['points']} "
                     "point(s) kept")
    return lines + _machines(info.get("across_machines"))


def _machines(shared: list[dict[str, Any]] | None) -> list[str]:
    """A map merged across machines: which, and the calls of the points flown on each."""
    if shared is None:
        return []
    lines = ["", "**Call times from more than one machine** (`--across-machines`): laps, "
             "excursions and iterations compare across the parts; milliseconds only within "
             "one machine (each part's is above). The points flown on more than one, median "
             "call per machine:", ""]
    for point in shared:
        calls = ", ".join(f"{ms:.2f} ms on {machine}"
                          for machine, ms in sorted(point["median_call_ms"].items()))
        lines.append(f"- {point['id']}: {calls}")
    return lines


def _cost(entry: Entry | None) -> str:
    if entry is None:
        return "-"
    return f"{ms_text(call(entry, 'median'))} / {ms_text(call(entry, 'p99'))}"


def answer_table(gs: list[Group]) -> list[str]:
    """The answers: per solver and form, the loosest tolerance and smallest budget, costs."""
    lines = ["## Answers", "", "| solver | constraints | form | reference last lap (s) | "
             "loosest sufficient tolerance | median / p99 ms | smallest sufficient budget | "
             "median / p99 ms |", "|---|---|---|---|---|---|---|---|"]
    for g in gs:
        ref = ("failed" if g.reference_flown else "not flown") if g.reference is None \
            else f"{g.reference:.2f}"
        cells = []
        for axis in ("tolerance", "budget"):
            why = g.unanswered(axis)
            rung = None if why else g.answer(axis)
            short = g.unflown(axis) if not why and rung is None else None
            text = why or rung_text(rung, axis) + (f" ({short}: the decisive one is not)"
                                               if short else "")
            cells += [text, "-" if why else _cost(g.at(axis, rung))]
        lines.append(f"| {g.solver} | {g.constraints} | {g.form} | {ref} | "
                     + " | ".join(cells) + " |")
    return lines + [""]


def other_optima(gs: list[Group]) -> list[str]:
    """Where 'none sufficient' says the closed loop differs, not that the solver is inexact.

    (:meth:`Group.other_optimum`.) Then the loosest tolerance within the lap margin of the
    solver's own tightest rung is given too, beside the rule's answer.
    """
    lines = []
    for g in gs:
        found = g.other_optimum()
        if found is None or g.reference is None:
            continue
        point, lap = found
        s, form = point["solves"], "" if g.form == "sparse" else f", {g.form}"
        own = g.answer("tolerance", reference=lap)
        lines.append(
            f"- {g.solver} ({g.constraints}{form}): at its tightest tolerance, "
            f"{rung_text(point['params']['value'], 'tolerance')}, its answers passed the "
            f"harness's check on {s['count'] - s['failed']} of {s['count']} steps, yet its "
            f"last lap is {lap:.2f} s, {(lap - g.reference) / g.reference:+.2%} on the "
            "reference's: an exact solve that picks another optimal vertex (LMPC's minimiser "
            "is not unique) learns other laps, so 'none sufficient' says that its closed loop "
            "differs, not that it is inexact. Against its own tightest rung the loosest "
            f"tolerance within {LAP_MARGIN:.0%} is {rung_text(own, 'tolerance')}.")
    return lines + [""] if lines else []


def _units(units: dict[str, str]) -> list[str]:
    """What the budgets cap, where a solver's cap counts other iterations than it reports."""
    return [f"{solver}'s budgets cap its {unit}." for solver, unit in sorted(units.items())] \
        + ([""] if units else [])


def twenty_hertz(g: Group, units: dict[str, str] | None = None) -> str:
    """What the sampling period buys solver ``g``: its iterations and the lap they reach.

    ``units`` names the solvers whose budgets cap other iterations than they count: their
    affordable iterations are not read as a budget.
    """
    cost = iteration_cost(g.points)
    fits = None if cost is None else cost.affordable()
    form = "" if g.form == "sparse" else f", {g.form}"
    head = f"At 20 Hz on this CPU, {g.solver} ({g.constraints}{form})"
    if cost is None:
        return f"{head}: no point flown yet with iterations and call times to fit."
    if fits is None:
        return f"{head}: no iteration fits in {PERIOD_MS:g} ms at the measured cost."
    within = [e for e in g.axis("budget") if e["params"]["value"] <= fits]
    rate = f"{cost.per_iteration_ms:.3f} ms per iteration + {cost.fixed_ms:.2f} ms per call"
    if g.solver in (units or {}):
        return (f"{head} affords about {fits} of its counted iterations a step ({rate}); "
                "its budgets cap other iterations (above), so no budget is read off them.")
    if not g.axis("budget"):
        return f"{head} affords about {fits} iterations a step ({rate}); no budget finished."
    if not within:
        return f"{head} affords about {fits} iterations a step ({rate}): below every budget."
    best = within[-1]
    lap = last_lap(best, g.laps)
    reached = "does not finish its laps" if lap is None else f"reaches lap {lap:.2f} s"
    return (f"{head} affords about {fits} iterations a step ({rate}); at budget "
            f"{int(best['params']['value'])} it {reached}"
            + ("" if g.reference is None else f" (reference {g.reference:.2f} s)") + ".")


def _twenty_hertz(gs: list[Group], units: dict[str, str], across: bool) -> list[str]:
    if not gs:
        return []
    where = " Each solver's CPU is the one its points were flown on (above)." if across else ""
    return ["The per-iteration cost is fitted to each point's median call time against its "
            f"median iterations (a fixed cost per call plus one per iteration).{where}", "",
            *[f"- {twenty_hertz(g, units)}" for g in gs], ""]
