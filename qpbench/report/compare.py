"""``qpbench compare BASE NEW``: per-case ratios, regressions and improvements, for CI.

Cases are matched by id. A deterministic figure that changed is a regression when it got
worse and an improvement when it got better: the status (to or from ``ok``), the number
of laps, a lap time (by more than ``lap_tol`` seconds), the count of failed solves, the
median iterations (by more than ``iter_tol``, relative) and the largest excursion outside
the tube (by more than ``excursion_tol`` metres). A case of BASE missing from NEW
regresses too. Improvements never fail the check; they say the baseline is out of date.

Timing (skipped with ``timing=False``, as between machines) is judged on the normalised
best-of-repeats call times of ``timing.json`` when both runs have one
(:mod:`qpbench.report.timing_check`, limit ``timing_limit``); otherwise on the ratio of
the closed-loop median calls (limit ``max_slowdown``), which on a loaded machine moves by
up to 1.46x between two runs of the same code.

The two runs must have flown one experiment: the same track (``meta.track``, its
geometry) and, where both say, the same world (``meta.world``: horizon, K_SS, MPC's lead,
the model), the same plant (``meta.plant``: its name and every parameter) and, per case,
the same safe set (its laps and its selection rule), form, plant and model; otherwise
every lap time would differ for another reason than the change, and the check refuses in
one line naming what differs.

``--format github`` prints what github-action-benchmark reads with its
``customSmallerIsBetter`` tool: a JSON list of ``{"name", "unit", "value"}``; per case the
median and p99 call times, the last lap, the failed solves, the failed share (100 % less
the success rate) and the largest excursion, and per backend of ``timing.json`` its
normalised best call.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from qpbench.errors import ConfigError
from qpbench.report.choice import call_ms
from qpbench.report.timing_check import (
    DEFAULT_LIMIT,
    compare_timing,
    load_line,
    normalised,
    other_machine,
)
from qpbench.results.inputs import first_difference
from qpbench.results.laps import last_lap_time
from qpbench.untrusted import shown


@dataclass(frozen=True)
class Limits:
    """How far NEW may move from BASE; each limit checked when built."""

    max_slowdown: float = 1.25
    lap_tol: float = 0.0
    iter_tol: float = 0.0
    excursion_tol: float = 0.0
    timing: bool = True
    timing_limit: float = DEFAULT_LIMIT

    def __post_init__(self) -> None:
        check_tolerances(self.max_slowdown, self.lap_tol, self.iter_tol, self.excursion_tol)
        if not (math.isfinite(self.timing_limit) and self.timing_limit > 1.0):
            raise ConfigError(f"--timing-limit must be a finite ratio above 1, "
                              f"got {self.timing_limit}")


@dataclass
class Comparison:
    """The outcome of comparing two results files."""

    lines: list[str] = field(default_factory=list)
    regressions: list[str] = field(default_factory=list)
    improvements: list[str] = field(default_factory=list)


def _laps(case: dict[str, Any]) -> list[float]:
    return [lap["lap_time_s"] for lap in case["laps"]]


def check_tolerances(max_slowdown: float, lap_tol: float, iter_tol: float,
                     excursion_tol: float = 0.0) -> None:
    """Raise :class:`ConfigError` for a limit that is not finite, or out of its range.

    A NaN compares false with everything, so a NaN tolerance would pass every change: it
    is refused here, with infinities and negative values (and a slowdown limit of 0).
    """
    for option, value, least in (("--max-slowdown", max_slowdown, None),
                                 ("--lap-tol", lap_tol, 0.0), ("--iter-tol", iter_tol, 0.0),
                                 ("--excursion-tol", excursion_tol, 0.0)):
        if not math.isfinite(value) or (value < least if least is not None else value <= 0):
            wanted = "a positive" if least is None else "at least 0 and"
            raise ConfigError(f"{option} must be {wanted} finite, got {value}")


def compare(base: dict[str, Any], new: dict[str, Any], limits: Limits | None = None,
            base_timing: dict[str, Any] | None = None,
            new_timing: dict[str, Any] | None = None) -> Comparison:
    """Compare every case of ``base`` with the same case in ``new``, and their timings."""
    limits = limits or Limits()
    same_experiment(base.get("meta", {}), new.get("meta", {}))
    out = Comparison()
    robust = limits.timing and base_timing is not None and new_timing is not None
    new_cases = {c["id"]: c for c in new["cases"]}
    for b in base["cases"]:
        n = new_cases.get(b["id"])
        if n is None:
            out.regressions.append(f"{b['id']}: missing from the new results")
        else:
            _same_case(b, n)
            _case(out, b, n, limits, judge_calls=limits.timing and not robust)
    extra = sorted(set(new_cases) - {c["id"] for c in base["cases"]})
    out.lines += [f"{name}: new case (not in the base)" for name in extra]
    if robust and base_timing is not None and new_timing is not None:
        _timing(out, base_timing, new_timing, limits.timing_limit)
    return out


def same_experiment(base: dict[str, Any], new: dict[str, Any]) -> None:
    """Refuse two runs' metadata that name another track or world (module docstring).

    Raises
    ------
    ConfigError
        Naming what differs. Files that do not say (older ones) are not held to it.

    """
    base_track, new_track = base.get("track"), new.get("track")
    if isinstance(base_track, dict) and isinstance(new_track, dict) and base_track != new_track:
        names = str(base_track.get("name", "?")), str(new_track.get("name", "?"))
        same = " (of one name, other geometry)" if names[0] == names[1] else ""
        raise ConfigError(f"BASE and NEW flew different tracks, {shown(names[0])} and "
                          f"{shown(names[1])}{same}: compare judges two runs of one experiment")
    base_world, new_world = base.get("world"), new.get("world")
    if isinstance(base_world, dict) and isinstance(new_world, dict):
        for key in sorted(set(base_world) & set(new_world), key=str):
            if base_world[key] != new_world[key]:
                raise ConfigError(f"BASE and NEW flew different worlds, {key} "
                                  f"{base_world[key]!r} and {new_world[key]!r}: compare "
                                  "judges two runs of one experiment")
    base_plant, new_plant = base.get("plant"), new.get("plant")
    if isinstance(base_plant, dict) and isinstance(new_plant, dict):
        found = first_difference(base_plant, new_plant)
        if found is not None:
            raise ConfigError(f"BASE and NEW flew different plants (plant.{found}): compare "
                              "judges two runs of one experiment")


CASE_DEFINED = ("safe_set_laps", "safe_set_from", "form", "plant", "model")
"""What a case's entry says of how it flew beyond its id: where BASE and NEW both say, it
must agree (its id leaves the one-lap safe set, the sparse form and the affine plant out,
and the safe set's selection rule is in none)."""


def _same_case(b: dict[str, Any], n: dict[str, Any]) -> None:
    """Refuse a case of NEW that has BASE's id but flew another way (:data:`CASE_DEFINED`)."""
    for key in CASE_DEFINED:
        if b.get(key) is not None and n.get(key) is not None and b[key] != n[key]:
            raise ConfigError(f"BASE and NEW flew {b['id']} differently: its {key} is "
                              f"{b[key]!r} in BASE, {n[key]!r} in NEW: compare judges two "
                              "runs of one experiment")


def _case(out: Comparison, b: dict[str, Any], n: dict[str, Any], limits: Limits,
          judge_calls: bool) -> None:
    """One case's line, regressions and improvements (its median call judged if asked)."""
    worse, better = _deterministic(b, n, limits)
    ratio = _ratio(b, n)
    if judge_calls and ratio is not None:
        if ratio > limits.max_slowdown:
            worse.append(f"median call {ratio:.2f}x slower (limit {limits.max_slowdown:g}x)")
        elif ratio < 1.0 / limits.max_slowdown:
            better.append(f"median call {1 / ratio:.2f}x faster (limit {limits.max_slowdown:g}x)")
    text = "-" if ratio is None else f"{ratio:.3f}x"
    changes = worse + better
    out.lines.append(f"{b['id']}: median call {text}"
                     + (f"; {'; '.join(changes)}" if changes else ""))
    out.regressions += [f"{b['id']}: {p}" for p in worse]
    out.improvements += [f"{b['id']}: {p}" for p in better]


def _timing(out: Comparison, base: dict[str, Any], new: dict[str, Any], limit: float) -> None:
    """The normalised timing check, its lines, regressions and improvements."""
    out.lines.append("timing (normalised best of repeats, timing.json; closed-loop medians "
                     "above not judged):")
    out.lines.append(f"  base: {load_line(base)}")
    out.lines.append(f"  new: {load_line(new)}")
    elsewhere = other_machine(base, new)
    if elsewhere is not None:
        out.lines.append(f"  not judged: {elsewhere}; make the baseline's timing.json on "
                         "this machine (python benchmarks/timing.py --out DIR)")
        return
    outcomes, missing = compare_timing(base, new, limit)
    for o in outcomes:
        out.lines.append(f"  {o.line()}")
        if o.regressed:
            out.regressions.append(o.line())
        elif o.improved:
            out.improvements.append(o.line())
    out.regressions += [f"{key}: missing from the new timing" for key in missing]


def _ratio(b: dict[str, Any], n: dict[str, Any]) -> float | None:
    if not b["solves"]["count"] or not n["solves"]["count"]:
        return None
    base, new = call_ms(b, "median"), call_ms(n, "median")
    return new / base if base > 0 and base != float("inf") else None


def _excursion(case: dict[str, Any]) -> float:
    return max((lap["max_track_violation_m"] for lap in case["laps"]), default=0.0)


def _deterministic(b: dict[str, Any], n: dict[str, Any],
                   limits: Limits) -> tuple[list[str], list[str]]:
    """The deterministic figures that got worse, and those that got better."""
    worse: list[str] = []
    better: list[str] = []

    def judge(got_worse: bool, text: str) -> None:
        (worse if got_worse else better).append(text)

    if b["status"] != n["status"]:
        judge(n["status"] != "ok", f"status {b['status']} -> {n['status']}")
    bl, nl = _laps(b), _laps(n)
    if len(bl) != len(nl):
        judge(len(nl) < len(bl), f"{len(bl)} laps -> {len(nl)}")
    for i, (x, y) in enumerate(zip(bl, nl), start=1):
        if abs(x - y) > limits.lap_tol:
            judge(y > x, f"lap {i} time {x:.2f} s -> {y:.2f} s")
    bf, nf = b["solves"]["failed"], n["solves"]["failed"]
    if bf != nf:
        judge(nf > bf, f"failed solves {bf} -> {nf}")
    bi, ni = b["solves"]["iterations"]["median"], n["solves"]["iterations"]["median"]
    if bi is not None and ni is not None and abs(ni - bi) > limits.iter_tol * abs(bi):
        judge(ni > bi, f"median iterations {bi:g} -> {ni:g}")
    be, ne = _excursion(b), _excursion(n)
    if abs(ne - be) > limits.excursion_tol:
        judge(ne > be, f"largest excursion {be:.3f} m -> {ne:.3f} m")
    return worse, better


def github_benchmark(results: dict[str, Any], timing: dict[str, Any] | None = None) -> str:
    """github-action-benchmark's ``customSmallerIsBetter`` JSON for a results file."""
    entries = []
    for c in results["cases"]:
        entries += _case_entries(c)
    if timing is not None:
        entries += [{"name": f"{key} normalised best call", "unit": "x calibration",
                     "value": round(ratio, 6)}
                    for key, (ratio, _) in normalised(timing).items()]
    return json.dumps(entries, indent=1)


def _case_entries(c: dict[str, Any]) -> list[dict[str, Any]]:
    """One case's entries: call times, last lap, failures, success and excursion."""
    entries: list[dict[str, Any]] = []
    solves = c["solves"]
    if solves["count"]:
        entries.append({"name": f"{c['id']} median call", "unit": "ms",
                        "value": round(call_ms(c, "median"), 6)})
        entries.append({"name": f"{c['id']} p99 call", "unit": "ms",
                        "value": round(call_ms(c, "p99"), 6)})
        entries.append({"name": f"{c['id']} failed solves", "unit": "solves",
                        "value": solves["failed"]})
        rate = solves.get("success_rate")
        if isinstance(rate, (int, float)):
            entries.append({"name": f"{c['id']} failed share (100 % - success rate)",
                            "unit": "%", "value": round(100.0 * (1.0 - rate), 4)})
    if c["laps"]:
        last = last_lap_time(c)
        if last is not None:  # a lap that did not finish has no time to chart
            entries.append({"name": f"{c['id']} last lap", "unit": "s", "value": last})
        entries.append({"name": f"{c['id']} largest excursion", "unit": "m",
                        "value": round(_excursion(c), 6)})
    return entries
