"""The report's section on the time-optimal lap: each LMPC lap's gap to it.

It appears when the run's directory holds ``optimal.npz`` (written there by ``qpbench
optimal --from DIR``) for the run's own track; the learning-curve figure then draws its
lap time as a horizontal line. An optimal lap of another plant, or of the same plant with
other parameters, is no yardstick of the run's laps: the section then says so in one line,
and no gap is given nor line drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench.errors import ResultsError
from qpbench.results.laps import lap_time
from qpbench.results.optimal_file import FILE_NAME, read_optimal
from qpbench.results.plant_record import plant_difference, plant_record
from qpbench.results.schema import SchemaError
from qpbench.untrusted import shown
from qpbench.world.drone import S, U
from qpbench.world.track import Track


@dataclass(frozen=True)
class Yardstick:
    """The run's optimal lap: its metadata, and why it is not the run's (None: it is)."""

    meta: dict[str, Any]
    mismatch: str | None = None
    """What differs between the lap's plant and the run's, in a phrase."""

    @property
    def lap_time_s(self) -> float | None:
        """Its lap time when it is a yardstick of the run's laps, else None."""
        return None if self.mismatch is not None else float(self.meta["lap_time_s"])


def read_yardstick(out: Path, track: Track, run_meta: dict[str, Any]) -> Yardstick | None:
    """``out``'s optimal lap when there is one of ``track``, else None.

    ``run_meta`` is the run's ``meta``: its plant (``meta.plant``; none, the affine model)
    must be the optimal lap's, name and parameters, for the lap to measure the run's.
    """
    path = out / FILE_NAME
    if not path.is_file():
        return None
    meta, _ = read_optimal(path)
    if meta.get("track") != track.name:
        return None
    try:
        run_plant = plant_record(run_meta.get("plant"), "meta.plant")
    except SchemaError as exc:
        raise ResultsError(f"{shown(out / 'results.json')} is damaged: {exc}") from exc
    return Yardstick(meta, plant_difference(meta["plant"], run_plant))


def yardstick_section(optimal: Yardstick | None, cases: list[dict[str, Any]]) -> list[str]:
    """The optimal lap, its check, and a table of each LMPC lap's gap to it (seconds)."""
    if optimal is None:
        return []
    if optimal.mismatch is not None:
        return ["## The time-optimal lap", "",
                f"{FILE_NAME} is a lap of the {optimal.mismatch} (the run's): no yardstick "
                f"of this run's laps, so no gap is given.", ""]
    meta = optimal.meta
    best, check = meta["lap_time_s"], meta.get("check", {})
    lmpc = [c for c in cases if c["controller"] == "lmpc" and c["laps"]]
    margin = meta.get("tube_margin_m") or 0.0
    tube = f", kept {margin:g} m inside the tube," if margin else " (not relaxed),"
    lines = ["## The time-optimal lap", "",
             f"A locally optimal lap of the same {_vehicle(meta)}{tube} "
             f"found by IPOPT (`qpbench optimal`, {FILE_NAME}): "
             f"**{best:.2f} s** ({meta['steps']} steps; {_fewest(meta)}). Checked "
             f"against the {'model' if meta['plant']['name'] == 'affine' else 'plant'}: "
             f"largest defect "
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


def _vehicle(meta: dict[str, Any]) -> str:
    """What the lap was flown on and held to: the affine model's boxes, the plant's bounds."""
    name, bounds = meta["plant"]["name"], meta.get("bounds")
    if name == "affine":
        return "model, input bounds, state box and tube"
    if bounds is None:
        return f"{name} plant, parameters, bounds and tube"
    return (f"{name} plant, parameters, bounds (pitch and roll to "
            f"{bounds['x_hi'][S.TH1]:g} rad, their rates to {bounds['x_hi'][S.DTH1]:g} rad/s, "
            f"thrust {bounds['u_lo'][U.THRUST]:g} to {bounds['u_hi'][U.THRUST]:g}) and tube")


def _fewest(optimal: dict[str, Any]) -> str:
    """Whether the search showed that one step fewer does not reach the finish."""
    fewer = optimal.get("unreached_steps")
    return (f"{fewer} do not reach the finish" if isinstance(fewer, int)
            else "not shown to be the fewest")
