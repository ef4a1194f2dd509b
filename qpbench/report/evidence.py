"""The report's evidence tables: failures by reason, harness cost, wall time, load, limits.

- failures: per case, how many solves failed for each reason
  (:mod:`qpbench.measure.acceptance`), the longest streak of consecutive failed steps
  and how many failed answers were applied;
- harness: per case, the first step (its setup and any first-call JIT warm-up) apart
  from the others, the harness overhead per step outside the backend call, the case's
  wall time and the machine's load average when it started and ended;
- known limitations, said with this run's figures where it has them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpbench.report.inputs import SolveTable
from qpbench.results.schema import ListOf, Num, Obj, SchemaError, check

Case = dict[str, Any]
CLOCK = Obj({"wall_s": Num(minimum=0)},
            {"load_start": ListOf(Num(minimum=0), min_len=1),
             "load_end": ListOf(Num(minimum=0), min_len=1)})
"""What the report reads of a case's ``clock`` (older files have none)."""


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return format(value, spec)


def failure_section(cases: list[Case]) -> list[str]:
    """Per case, its failed solves by reason, its longest failure streak, answers applied."""
    solved = [c for c in cases if c.get("solver") and c["solves"]["count"]]
    reasons = sorted({k for c in solved for k in c["solves"].get("failures_by_reason") or {}})
    if not solved:
        return []
    heads = "".join(f" {r} |" for r in reasons)
    lines = ["## Failures by reason", "",
             f"| case | solves | failed |{heads} longest streak | failed answers applied |",
             "|---|---|---|" + "---|" * len(reasons) + "---|---|"]
    for c in solved:
        s, by = c["solves"], c["solves"].get("failures_by_reason") or {}
        streak = max((lap["max_failure_streak"] for lap in c["laps"]), default=0)
        cells = "".join(f" {by.get(r, 0)} |" for r in reasons)
        lines.append(f"| {c['id']} | {s['count']} | {s['failed']} |{cells} {streak} | "
                     f"{_fmt(s.get('failed_answers_applied'), 'd')} |")
    return lines + ["", "Longest streak: the most consecutive failed steps within a lap. A "
                    "failed step's answer is applied when its planned inputs hold their "
                    "bounds (`--on-failure answer`).", ""]


def clock(case: Case) -> dict[str, Any] | None:
    """The case's wall time and load, checked; None when the file has none or a bad one."""
    value = case.get("clock")
    if value is None:
        return None
    try:
        check(value, CLOCK, f"{case['id']}.clock")
    except SchemaError:
        return None
    return dict(value)


def _load(values: list[float] | None) -> str:
    return "-" if not values else f"{values[0]:.2f}"


def _harness_row(case: Case, table: SolveTable | None) -> str:
    """One case's row: its first step apart, the overhead of the others, wall time, load."""
    clk = clock(case)
    first_call = first_overhead = None
    stats = "-"
    if table is not None and table.call_ms.size:
        first_call, first_overhead = float(table.call_ms[0]), float(table.overhead_ms[0])
        later = table.overhead_ms[1:][np.isfinite(table.overhead_ms[1:])]
        if later.size:
            median, p99 = np.quantile(later, [0.5, 0.99])
            stats = f"{median:.3f} / {p99:.3f} / {later.max():.2f}"
    return (f"| {case['id']} | {_fmt(first_call, '.2f')} | {_fmt(first_overhead, '.2f')} | "
            f"{stats} | {_fmt(clk['wall_s'] if clk else None, '.1f')} | "
            f"{_load(clk.get('load_start') if clk else None)} / "
            f"{_load(clk.get('load_end') if clk else None)} |")


def harness_section(cases: list[Case], tables: dict[str, SolveTable]) -> list[str]:
    """Per case: first step apart, the harness overhead of the others, wall time and load."""
    lines = ["## Harness cost, wall time and machine load", "",
             "| case | first call ms | first step overhead ms | overhead median / p99 / max "
             "ms (later steps) | wall time s | load at start / end (1 min) |",
             "|---|---|---|---|---|---|"]
    lines += [_harness_row(c, tables.get(c["id"])) for c in cases]
    return lines + ["", "Overhead: harness time per step outside the backend call (building "
                    "the step's values, judging the answer, stepping the plant). The first "
                    "step, which pays the backend's setup and any first-call JIT warm-up, is "
                    "kept apart. Wall time: the whole case, from its start (in its worker's "
                    "parent) to its results. Load: the machine's 1-minute load average; "
                    "above its cores, the cases shared the processors with other work.", ""]


def limitations(cases: list[Case], replays: list[dict[str, Any]],
                meta: dict[str, Any]) -> list[str]:
    """What this report cannot tell, in words, with the run's figures where it has them."""
    cores = meta["machine"].get("cores")
    lmpc_laps = max((len(c["laps"]) for c in cases if c["controller"] == "lmpc"), default=0)
    items = [
        f"One run on one machine ({cores} cores); timings move with other work on it: "
        "compare cases of this run with each other, not with another machine's.",
        "In the closed loop each solver flies its own laps, so its QPs differ from the "
        "others' after the first divergence; only the open-loop tables compare identical QPs.",
        "The open-loop replays cover the MPC lap and the first LMPC lap"
        + (f" of {lmpc_laps}" if lmpc_laps > 1 else "") + "; later LMPC laps, with larger "
        "safe sets, are not replayed.",
        "Suboptimality is measured against one reference solver at 1e-9; where it is a "
        "contestant its own accuracy is judged against itself.",
        "With the paper's LMPC costs the minimiser is not unique: two exact solvers may "
        "apply different inputs, so |u0 - u0_ref| bounds the difference, not the error.",
        "The settings are each solver's defaults plus the pinned ones listed above; tuned "
        "settings may move a solver in the ranking.",
    ]
    if not any(e.get("repeats", 1) > 1 for r in replays for e in r["entries"]):
        items.append("The replay made one repeat: no tie margin was measured.")
    if meta.get("parallel_load"):
        items.append("Cases ran side by side: their timings include each other's load.")
    items += build_notes(meta)
    return ["## Known limitations", "", *[f"- {item}" for item in items], ""]


def build_notes(meta: dict[str, Any]) -> list[str]:
    """A sentence per solver whose build changes what its times mean (``meta.solver_builds``).

    HPIPM's speed is BLASFEO's: a generic BLASFEO needs no vector instruction beyond the
    x86-64 baseline, so its times are not those of the AVX2 builds HPIPM is deployed with.
    """
    notes = []
    for name, build in sorted(meta.get("solver_builds", {}).items()):
        target = build.get("blasfeo_target")
        if target is None:
            continue
        if target == "GENERIC":
            notes.append(
                f"{name} ran on BLASFEO {build.get('blasfeo', '?')}, a generic build (needs "
                f"{build.get('blasfeo_needs', 'no vector instructions')}: plain C at the "
                "x86-64 SSE2 level), so its milliseconds per iteration are those of that "
                "build, not of the AVX2 build HPIPM is deployed with (acados compiles one); "
                "its iterations and accuracy do not depend on the build.")
        else:
            notes.append(f"{name} ran on BLASFEO {build.get('blasfeo', '?')}, target {target}.")
    return notes
