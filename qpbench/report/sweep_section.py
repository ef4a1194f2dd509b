"""The report's sweep section: solve time and lap time against each swept parameter."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from qpbench.report import figures
from qpbench.results.laps import last_lap_time


def sweep_section(meta: dict[str, Any], cases: list[dict[str, Any]], fig_dir: Path,
                   out: Path) -> list[str]:
    """Plots of solve time and lap time against every parameter the sweep varied.

    A case on the condensed or stage-wise form is timed with the form's work around its
    call (``step_ms``), as everywhere in the report.
    """
    swept = [c for c in cases if "params" in c and c["laps"]]
    if "sweep" not in meta or not swept:
        return []
    info = meta["sweep"]
    lines = ["## Sweep", "", f"{info['points']} points from `{info['file']}`, run on "
             f"{info['ran_on']}."]
    if info["parallel_load"]:
        lines += ["", "**Measured under parallel load**: points ran side by side, so their "
                  "times are not those of a quiet machine; compare them with each other."]
    for param in ("horizon", "safe_set_points", "laps", "mpc_lead_m"):
        if len({c["params"].get(param) for c in swept} - {None}) < 2:
            continue
        series: dict[str, list[tuple[float, float, float]]] = {}
        for c in (c for c in swept if param in c["params"]):
            others = {k: v for k, v in c["params"].items() if k != param}
            label = _case_name(c) + \
                "".join(f" {k}={v}" for k, v in others.items() if k != "track")
            solves = c["solves"]
            median = (solves.get("step_ms") or solves.get("call_ms") or {}).get("median") \
                or float("nan")
            series.setdefault(label, []).append(
                (c["params"][param], median, _or_nan(last_lap_time(c))))
        path = figures.sweep_plot(param, series, fig_dir / f"sweep_{param}.png")
        lines += ["", f"![Solve time and lap time against {param}]"
                  f"({path.relative_to(out).as_posix()})"]
    return lines + [""]


def _case_name(case: dict[str, Any]) -> str:
    """The case apart from its swept numbers.

    Its controller, solver, mode, profile and constraints, and its QP form and safe-set
    laps where they are not the paper's.
    """
    parts = [case.get(k) for k in ("controller", "solver", "mode", "profile", "constraints")]
    if case.get("form") not in (None, "sparse"):
        parts.append(case["form"])
    if case.get("safe_set_laps") not in (None, 1):
        parts.append(f"L{case['safe_set_laps']}")
    return "/".join(str(p) for p in parts if p)


def _or_nan(value: float | None) -> float:
    """A figure's value: NaN (no point drawn) for none."""
    return float("nan") if value is None else value
