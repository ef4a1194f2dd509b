"""``qpbench merge``: a tradeoff map flown in parts, made one.

A tradeoff's points are independent cases, so a map may be flown in parts: by several
commands (a solver or a constraint form each), on several days, or on several machines of
one kind. Merged, they are the map one command over the union of their grids would have
written, wholly or partly flown: its grid is the union (solvers, constraint forms, QP forms,
the ladders), each point once, and ``qpbench tradeoff --resume`` on the merged directory
flies whatever the union has that no part flew (when the parts' tables were merged too).

What must agree, or the merge is refused in one line: the world (the track and its digest,
laps, horizon, safe-set size), the rules (reference, on-failure choice, preset, solver
settings), qpbench's version, each solver's version, and the machine's CPU model and cores
(the points' call times go side by side in one figure and one Pareto front), unless
``across_machines``: then each part's machine is recorded, and for each point flown on more
than one machine its median call on each (``meta.tradeoff.across_machines``), which the
report shows as the measured ratio between them. A point that two parts flew (the LQR lap,
a reference) must have flown the same laps, lap times and excursions, which do not depend
on the machine's speed; the first part's is kept. A time limit is the machine's, not the
flight's: where one part's point stopped at its time limit (``timeout``), its laps must be
the first laps of the other's, and the flight that went further is kept (one that ended,
else the one with more laps), its tables with it.

The tables (``solves.csv``, ``laps.npz``) are merged when every part has both; else the
merged directory holds ``results.json`` alone, which is all the report reads, and its
metadata says which part lacked them (such a map is not resumed: a part flown later is
merged in instead).
"""

from __future__ import annotations

import copy
import datetime as dt
from pathlib import Path
from typing import Any

from qpbench.errors import ResultsError
from qpbench.results.files import ResultsWriter, load_results, read_tables
from qpbench.run.summary import SOLVES_COLUMNS
from qpbench.run.tradeoff import LADDERS, TradeoffSpec, budget_units, plan_points
from qpbench.run.tradeoff_run import planned_rungs, spec_in
from qpbench.untrusted import shown

AGREE = ("track", "laps", "horizon", "safe_set_points", "reference", "on_failure", "quick")
"""The grid's values every part must share (the rest of the grid is united)."""
LAP_TIME_TOL_S = 1e-9
EXCURSION_TOL_M = 1e-6
"""How far the same point's laps may differ between two parts (lap times are whole steps;
an excursion is the same arithmetic on the same machine)."""


def merge_tradeoffs(parts: list[Path], out: Path, argv: list[str],
                    across_machines: bool = False) -> ResultsWriter:
    """Write the merged map of the tradeoffs in ``parts`` to ``out``; its writer.

    Raises
    ------
    ResultsError
        In one line, when a part is not a tradeoff, or the parts disagree on what must
        agree (module docstring), or a part's tables are there but unreadable.

    """
    docs = [load_results(part) for part in parts]
    specs = [spec_in(doc["meta"], part, "to merge") for doc, part in zip(docs, parts, strict=True)]
    for number in range(1, len(docs)):
        _check_agree(docs[0], specs[0], parts[0], docs[number], specs[number], parts[number],
                     across_machines)
        _check_versions(docs[:number], docs[number], parts[number])
    union = _union(specs)
    points = plan_points(union)
    grids = [{p.id for p in plan_points(spec)} for spec in specs]
    cases, taken = _cases(docs, parts, grids)
    writer = ResultsWriter(out, _meta(docs, parts, union, points, taken, grids, argv),
                           SOLVES_COLUMNS)
    cpus = sorted({str(doc["meta"]["machine"]["cpu"]) for doc in docs})
    if len({_machine(doc["meta"]) for doc in docs}) > 1:
        writer.meta["tradeoff"]["across_machines"] = _shared_calls(docs)
        writer.meta["machine"]["cpu"] = f"{len(cpus)} CPU models: {'; '.join(cpus)}"
    missing = next((part for part in parts if not _has_tables(part)), None)
    if missing is not None:
        writer.meta["tradeoff"]["tables"] = (f"results.json only: '{missing}' has no "
                                             "solves.csv or laps.npz")
        writer.extend(cases, [], {})
        writer.save(tables=False)
        return writer
    writer.meta["tradeoff"]["tables"] = "merged"
    for part, ids in zip(parts, taken, strict=True):
        rows, traces = read_tables(part, SOLVES_COLUMNS, f"cannot merge {shown(part)}")
        writer.extend([c for c in cases if c["id"] in ids],
                      (r for r in rows if r and r[0] in ids),
                      {k: v for k, v in traces.items() if k.rsplit("/", 2)[0] in ids})
    writer.save()
    return writer


def _check_agree(first: dict[str, Any], spec0: TradeoffSpec, part0: Path,
                 doc: dict[str, Any], spec: TradeoffSpec, part: Path,
                 across_machines: bool) -> None:
    """Refuse a part that does not share ``first``'s world, rules, qpbench and machine."""
    head = f"cannot merge {shown(part)} with {shown(part0)}:"
    for name in AGREE:
        if getattr(spec, name) != getattr(spec0, name):
            raise ResultsError(f"{head} its {name.replace('_', ' ')} is "
                               f"{getattr(spec, name)!r}, not {getattr(spec0, name)!r}")
    meta, meta0 = doc["meta"], first["meta"]
    if _digest(meta) != _digest(meta0):
        raise ResultsError(f"{head} they flew different tracks (SHA-256 {_digest(meta)[:12]} "
                           f"and {_digest(meta0)[:12]})")
    if meta["tradeoff"].get("settings", {}) != meta0["tradeoff"].get("settings", {}):
        raise ResultsError(f"{head} they set solver settings differently (--set)")
    if meta.get("qpbench_version") != meta0.get("qpbench_version"):
        raise ResultsError(f"{head} qpbench {meta.get('qpbench_version')} against "
                           f"{meta0.get('qpbench_version')}")
    if _machine(meta) != _machine(meta0) and not across_machines:
        raise ResultsError(f"{head} they ran on different machines ({_machine(meta)} and "
                           f"{_machine(meta0)}): their call times do not compare "
                           "(--across-machines merges them, each time marked by machine)")


def _check_versions(before: list[dict[str, Any]], doc: dict[str, Any], part: Path) -> None:
    """Refuse a part whose solver versions differ from any earlier part's."""
    known = _versions(before)
    for name, version in _versions([doc]).items():
        if name in known and known[name] != version:
            raise ResultsError(f"cannot merge {shown(part)}: it flew {name} {version}, an earlier "
                               f"part {known[name]}")


def _digest(meta: dict[str, Any]) -> str:
    inputs = meta.get("inputs")
    return str(inputs.get("track_sha256")) if isinstance(inputs, dict) else "(none stored)"


def _machine(meta: dict[str, Any]) -> str:
    machine = meta.get("machine")
    if not isinstance(machine, dict):
        return "an unknown machine"
    return f"{machine.get('cpu')}, {machine.get('cores')} cores"


def _versions(docs: list[dict[str, Any]]) -> dict[str, str]:
    versions: dict[str, str] = {}
    for doc in docs:
        stored = doc["meta"].get("solver_versions")
        versions.update(stored if isinstance(stored, dict) else {})
    return versions


def _union(specs: list[TradeoffSpec]) -> TradeoffSpec:
    """The grid of one command over every part's: the parts' lists united, in order."""
    def united(name: str) -> tuple[Any, ...]:
        return tuple(dict.fromkeys(v for spec in specs for v in getattr(spec, name)))

    first = specs[0]
    return TradeoffSpec(
        solvers=united("solvers"), constraints=united("constraints"), forms=united("forms"),
        ladders=tuple(name for name in LADDERS if name in united("ladders")),
        tolerances=tuple(sorted(united("tolerances"), reverse=True)),
        budgets=tuple(sorted(united("budgets"))),
        **{name: getattr(first, name) for name in AGREE})


def _cases(docs: list[dict[str, Any]], parts: list[Path],
           grids: list[set[str]]) -> tuple[list[dict[str, Any]], list[set[str]]]:
    """Every point once, in the parts' order, and the ids each part gives.

    Only the cases that are points of their own part's grid (``grids``, its stored spec's
    ids) are taken: a case the file holds beside them (edited in, or another command's)
    is none of the map's, and each part's count of them is recorded (``left_out``).
    """
    kept: dict[str, tuple[dict[str, Any], Path, int]] = {}
    for number, (doc, part) in enumerate(zip(docs, parts, strict=True)):
        for case in doc["cases"]:
            if case["id"] not in grids[number]:
                continue
            held = kept.get(case["id"])
            if held is None or _check_same(held[0], held[1], case, part):
                kept[case["id"]] = (case, part, number)
    taken = [{i for i, (_, _, n) in kept.items() if n == number} for number in range(len(docs))]
    return [copy.deepcopy(case) for case, _, _ in kept.values()], taken


def _check_same(case0: dict[str, Any], part0: Path, case: dict[str, Any], part: Path) -> bool:
    """Refuse two parts whose flights of one point differ; whether ``case`` goes further.

    Flights that both ended must agree in status and every lap. Where one stopped at its
    time limit, the laps it flew must be the other's first ones; the one that went
    further (ended, else more laps) is the point's.
    """
    head = f"cannot merge: {shown(part0)} and {shown(part)} flew {case['id']} differently"
    timed_out = "timeout" in (case["status"], case0["status"])
    if not timed_out and (case["status"] != case0["status"]
                          or len(case["laps"]) != len(case0["laps"])):
        raise ResultsError(f"{head} ({case0['status']}, {len(case0['laps'])} laps against "
                           f"{case['status']}, {len(case['laps'])} laps)")
    for number, (a, b) in enumerate(zip(case0["laps"], case["laps"]), 1):
        if abs(a["lap_time_s"] - b["lap_time_s"]) > LAP_TIME_TOL_S or \
                abs(a["max_track_violation_m"] - b["max_track_violation_m"]) > EXCURSION_TOL_M:
            raise ResultsError(f"{head} (lap {number}: {a['lap_time_s']:.2f} s, "
                               f"{a['max_track_violation_m']:.3f} m out against "
                               f"{b['lap_time_s']:.2f} s, {b['max_track_violation_m']:.3f} m)")
    return _reach(case) > _reach(case0)


def _reach(case: dict[str, Any]) -> tuple[bool, int]:
    """How far a flight went: whether it ended (not at its time limit), then its laps."""
    return case["status"] != "timeout", len(case["laps"])


def _meta(docs: list[dict[str, Any]], parts: list[Path], union: TradeoffSpec,
          points: list[Any], taken: list[set[str]], grids: list[set[str]],
          argv: list[str]) -> dict[str, Any]:
    """The first part's metadata, with the union's grid and where each point came from."""
    meta = copy.deepcopy(docs[0]["meta"])
    commits = {doc["meta"].get("qpbench_commit") for doc in docs}
    info = meta["tradeoff"]
    meta.update(command=["qpbench", *argv], solver_versions=_versions(docs),
                qpbench_commit=commits.pop() if len(commits) == 1 else None,
                start_time=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"))
    meta.pop("resumed", None)
    info.update(spec=union.as_data(), points=len(points), rungs=planned_rungs(points),
                budget_units=budget_units(union.solvers),
                ran_on=f"{len(parts)} merged runs",
                parallel_load=any(doc["meta"]["tradeoff"].get("parallel_load", True)
                                  for doc in docs),
                parts=[_part(doc, part, ids, sum(c["id"] not in grid for c in doc["cases"]))
                       for doc, part, ids, grid in zip(docs, parts, taken, grids,
                                                       strict=True)])
    return meta


def _shared_calls(docs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each point flown on more than one machine, with its median call on each."""
    calls: dict[str, dict[str, float]] = {}
    for doc in docs:
        for case in doc["cases"]:
            median = (case["solves"].get("call_ms") or case["solves"]["solve_ms"]).get("median")
            if isinstance(median, (int, float)) and 0 <= median < float("inf") and \
                    case["solves"]["count"]:
                calls.setdefault(case["id"], {}).setdefault(_machine(doc["meta"]),
                                                            float(median))
    return [{"id": point, "median_call_ms": by} for point, by in calls.items() if len(by) > 1]


def _part(doc: dict[str, Any], part: Path, ids: set[str], left_out: int) -> dict[str, Any]:
    meta = doc["meta"]
    return {"dir": str(part), "command": meta.get("command"), "machine": _machine(meta),
            "qpbench_commit": meta.get("qpbench_commit"), "start_time": meta.get("start_time"),
            "ran_on": _text(meta["tradeoff"].get("ran_on")), "points": len(ids),
            "cases": sorted(ids), "left_out": left_out}


def _text(value: Any) -> str | None:
    """A part's stored text, or None where it is not text (the file is anyone's)."""
    return value if isinstance(value, str) else None


def _has_tables(part: Path) -> bool:
    return (part / "solves.csv").exists() and (part / "laps.npz").exists()
