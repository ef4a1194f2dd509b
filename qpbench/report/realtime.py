"""The real-time verdict: each case's backend calls against the budget, not a ranking of maxima.

The budget is the run's ``--budget-ms`` when it set one, else the 50 ms sampling period
(the case's ``deadline_ms``). A case meets it when no call of any of its steps took
longer. The counts of calls over the budget and the worst call are over every solve of the
case (``results.json``); the p99.9 and the shares of steps under budgets from 1 to 50 ms
are over the rows of ``solves.csv``.

Every verdict says the load it was measured under: the machine's 1-minute load average
when the case started and when it ended (each case's ``clock`` in ``results.json``), as a
call that met 50 ms on a machine with twice as many runnable processes as cores says
something else than one that met it on a quiet one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qpbench.report.evidence import clock

SAMPLING_MS = 50.0
"""The sampling period, the budget when the run set none."""
BUDGETS_MS = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
"""The budgets at which the share of steps within budget is shown."""

Case = dict[str, Any]


def budget_ms(case: Case) -> float:
    """The case's budget: its ``--budget-ms``, else its deadline, else the sampling period."""
    s = case["solves"]
    for key in ("budget_ms", "deadline_ms"):
        if isinstance(s.get(key), (int, float)) and s[key] > 0:
            return float(s[key])
    return SAMPLING_MS


def misses(case: Case) -> int | None:
    """How many of the case's calls took longer than its budget (None if not counted)."""
    s = case["solves"]
    key = "budget_misses" if s.get("budget_ms") else "deadline_misses"
    value = s.get(key)
    return int(value) if isinstance(value, (int, float)) else None


def worst_ms(case: Case) -> float | None:
    """The case's slowest step of the solver: its call and the form's work (or the call)."""
    solves = case["solves"]
    value = (solves.get("step_ms") or solves.get("call_ms") or solves["solve_ms"]).get("max")
    return float(value) if isinstance(value, (int, float)) else None


def meets(case: Case) -> bool:
    """Whether every call of the case stayed within its budget."""
    return misses(case) == 0 and case["status"] == "ok"


def load(case: Case) -> tuple[float, float] | None:
    """The 1-minute load average when the case started and ended (None if not recorded)."""
    clk = clock(case)
    if clk is None or not clk.get("load_start") or not clk.get("load_end"):
        return None
    return float(clk["load_start"][0]), float(clk["load_end"][0])


def load_words(case: Case) -> str:
    """``at load 3.0 to 3.1``: what the case's times were measured under."""
    value = load(case)
    if value is None:
        return "load not recorded"
    start, end = (f"{v:.1f}" for v in value)
    return f"at load {start}" if start == end else f"at load {start} to {end}"


def verdict(case: Case) -> str:
    """The case's verdict in words: met on every step, or by how much it is missed.

    It ends with the load the case was measured under (:func:`load_words`).
    """
    budget, over, worst = budget_ms(case), misses(case), worst_ms(case)
    if over is None or worst is None:
        return "not counted"
    if over == 0:
        return f"met on every step (worst {worst:.1f} ms), {load_words(case)}"
    return (f"missed on {over} of {case['solves']['count']} steps, the worst by "
            f"{worst - budget:.1f} ms ({worst:.1f} ms), {load_words(case)}")


def group_verdict(group: list[Case], calls: dict[str, np.ndarray]) -> str:
    """One line for a group: who meets the budget on every step, or that no case does."""
    budget = max(budget_ms(c) for c in group)
    met = [c for c in group if meets(c)]
    if met:
        by = ", ".join(f"{c['id']} ({load_words(c)})" for c in met)
        return f"- **Real time** ({budget:g} ms budget): met on every step by {by}."
    counted = [c for c in group if misses(c) is not None]
    if not counted:
        return f"- **Real time** ({budget:g} ms budget): no case counted its misses."
    best = min(counted, key=lambda c: (misses(c) or 0, worst_ms(c) or 0.0))
    return (f"- **Real time** ({budget:g} ms budget): **no case meets it on every step**; "
            f"the closest is {best['id']}, {verdict(best)}.")


def _p999(times: np.ndarray | None) -> float | None:
    if times is None or not np.isfinite(times).any():
        return None
    return float(np.quantile(times[np.isfinite(times)], 0.999))


def shares(times: np.ndarray | None) -> list[float | None]:
    """The share of steps whose call took at most each of :data:`BUDGETS_MS`."""
    if times is None or not times.size:
        return [None] * len(BUDGETS_MS)
    return [float(np.mean(times <= b)) for b in BUDGETS_MS]


def realtime_section(cases: list[Case], calls: dict[str, np.ndarray],
                     cores: int | None = None) -> list[str]:
    """The section: per case, the verdict, p99.9 and the shares of steps within budgets.

    ``cores``, the machine's, says when a case's load was past what the cores could run.
    """
    solved = [c for c in cases if c.get("solver") and c["solves"]["count"]]
    if not solved:
        return []
    heads = " | ".join(f"<= {b:g} ms" for b in BUDGETS_MS)
    lines = ["## Real time", "",
             "Each case's backend calls against its budget (the 50 ms sampling period, or "
             "`--budget-ms`). Shares: of the steps in `solves.csv`. Each verdict says the "
             "load it was measured under: the machine's 1-minute load average when the case "
             "started and ended; " + _cores_words(cores), "",
             f"| case | budget ms | verdict | p99.9 ms | {heads} |",
             "|---|---|---|---|" + "---|" * len(BUDGETS_MS)]
    for c in solved:
        times = calls.get(c["id"])
        cells = " | ".join("-" if s is None else f"{100 * s:.1f} %" for s in shares(times))
        p = _p999(times)
        lines.append(f"| {c['id']} | {budget_ms(c):g} | {verdict(c)} | "
                     f"{'-' if p is None else format(p, '.2f')} | {cells} |")
    if not any(meets(c) for c in solved):
        lines += ["", "No solver meets the budget on every step of every case."]
    loaded = [c["id"] for c in solved if cores and (load(c) or (0.0, 0.0))[1] > cores]
    if loaded:
        lines += ["", f"**Loaded**: {', '.join(loaded)} ended with more runnable processes "
                  f"than the machine's {cores} cores; their times are longer than a quiet "
                  "machine's, and a budget they missed may be met there."]
    return lines + [""]


def _cores_words(cores: int | None) -> str:
    if not cores:
        return "above the machine's core count, its calls shared the cores with other work."
    return (f"above {cores} (this machine's cores), its calls shared the cores with other "
            "work.")
