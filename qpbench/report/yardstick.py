"""The report's section on the time-optimal lap: each LMPC lap's gap to it.

It appears when the run's directory holds ``optimal.npz`` (written there by ``qpbench
optimal --from DIR``) for the run's own track; the learning-curve figure then draws its
lap time as a horizontal line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from qpbench.results.laps import lap_time
from qpbench.results.optimal_file import FILE_NAME, read_optimal
from qpbench.world.track import Track


def read_yardstick(out: Path, track: Track) -> dict[str, Any] | None:
    """The metadata of ``out``'s optimal lap when there is one of ``track``, else None."""
    path = out / FILE_NAME
    if not path.is_file():
        return None
    meta, _ = read_optimal(path)
    return meta if meta.get("track") == track.name else None


def yardstick_section(optimal: dict[str, Any] | None, cases: list[dict[str, Any]]) -> list[str]:
    """The optimal lap, its check, and a table of each LMPC lap's gap to it (seconds)."""
    if optimal is None:
        return []
    best, check = optimal["lap_time_s"], optimal.get("check", {})
    lmpc = [c for c in cases if c["controller"] == "lmpc" and c["laps"]]
    lines = ["## The time-optimal lap", "",
             f"A locally optimal lap of the same model, input bounds, state box and tube "
             f"(not relaxed), found by IPOPT (`qpbench optimal`, {FILE_NAME}): "
             f"**{best:.2f} s** ({optimal['steps']} steps; {_fewest(optimal)}). Checked "
             f"against the model: largest defect "
             f"{check.get('defect', float('nan')):.1e}, input excess "
             f"{check.get('input_excess', float('nan')):.1e}, outside the tube "
             f"{check.get('tube_excess_m', float('nan')):.1e} m.", ""]
    if not lmpc:
        return lines
    lines += ["Gap of each LMPC lap to it, s (a negative gap is a lap that left the tube; "
              "its largest excursion is in the cases' table):", "",
              "| lap | " + " | ".join(c["id"] for c in lmpc) + " |",
              "|---|" + "---|" * len(lmpc)]
    for n in range(max(len(c["laps"]) for c in lmpc)):
        times = [lap_time(c["laps"][n]) if n < len(c["laps"]) else None for c in lmpc]
        cells = ["-" if t is None else f"{t - best:+.2f}" for t in times]
        lines.append(f"| {n + 1} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _fewest(optimal: dict[str, Any]) -> str:
    """Whether the search showed that one step fewer does not reach the finish."""
    fewer = optimal.get("unreached_steps")
    return (f"{fewer} do not reach the finish" if isinstance(fewer, int)
            else "not shown to be the fewest")
