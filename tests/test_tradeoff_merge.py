"""qpbench merge: tradeoff maps flown in parts, made one (hand-made parts, and flown ones)."""

import json
import tempfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import one_error

from qpbench.errors import ResultsError
from qpbench.results.files import ResultsWriter, load_results, metadata
from qpbench.run.summary import SOLVES_COLUMNS
from qpbench.run.tradeoff import TradeoffSpec, plan_points
from qpbench.run.tradeoff_merge import merge_tradeoffs
from qpbench.run.tradeoff_run import planned_rungs
from qpbench.solvers import available

SOLVERS = [s for s in ("piqp", "clarabel") if s in available()]
pytestmark = pytest.mark.skipif("piqp" not in SOLVERS, reason="the reference needs piqp")


def spec_of(solvers=("piqp",), constraints=("safe",), tolerances=(0.1,), budgets=(5,),
            laps=2):
    return TradeoffSpec(solvers=tuple(solvers), constraints=tuple(constraints),
                        tolerances=tuple(tolerances), budgets=tuple(budgets), track="loop",
                        laps=laps, reference="piqp")


def lap_time(point_id, lap):
    """A lap time that is the same wherever the point is flown (as a real one is)."""
    return 10.0 + (zlib.crc32(f"{point_id}/{lap}".encode()) % 200) * 0.05


def case_of(point):
    laps = point.laps
    stats = {"median": 2.0, "p99": 5.0, "max": 9.0}
    return {"id": point.id, "controller": point.case.controller, "solver": point.case.solver,
            "mode": point.case.mode, "profile": point.case.profile, "track": "loop",
            "constraints": point.case.constraints, "status": "ok", "error": None,
            "laps": [{"lap": n, "completed": True, "lap_time_s": lap_time(point.id, n),
                      "max_track_violation_m": 0.0, "max_failure_streak": 0}
                     for n in range(1, laps + 1)],
            "solves": {"count": 10, "failed": 0, "iterations": {"median": 9.0},
                       "solve_ms": stats, "call_ms": stats},
            "params": point.params}


def part(out, spec, machine_cpu=None, digest="d" * 64, with_tables=True, drop=()):
    """A tradeoff directory of ``spec``, every point flown (but those in ``drop``)."""
    meta = {**metadata(["qpbench", "tradeoff", "--out", str(out)], {"piqp": "0.7.0"}),
            "inputs": {"track": "loop", "track_file": None, "track_sha256": digest},
            "tradeoff": {"spec": spec.as_data(), "points": len(plan_points(spec)),
                         "ran_on": "1 local worker(s)", "parallel_load": False,
                         "reference": {"solver": "piqp", "profile": "high", "why": "w"},
                         "settings": {}}}
    if machine_cpu is not None:
        meta["machine"]["cpu"] = machine_cpu
    writer = ResultsWriter(out, meta, SOLVES_COLUMNS)
    for point in plan_points(spec):
        if point.id not in drop:
            rows = [(point.id, *["1"] * (len(SOLVES_COLUMNS) - 1))] * 2
            trace = {f"{point.id}/lap1/s": np.full(3, lap_time(point.id, 1))}
            writer.extend([case_of(point)], rows, trace)
    writer.save()
    if not with_tables:
        (out / "solves.csv").unlink()
    return out


def solves_by_case(out):
    rows = (out / "solves.csv").read_text().splitlines()[1:]
    found = {}
    for row in rows:
        found[row.split(",")[0]] = found.get(row.split(",")[0], 0) + 1
    return found


def test_two_parts_make_the_map_of_their_united_grid(tmp_path):
    a = part(tmp_path / "a", spec_of(tolerances=(0.1,), budgets=(5,)))
    b = part(tmp_path / "b", spec_of(tolerances=(0.01,), budgets=(5, 10),
                                     constraints=("paper", "safe")))
    writer = merge_tradeoffs([a, b], tmp_path / "m", ["merge", str(a), str(b)])
    union = spec_of(tolerances=(0.1, 0.01), budgets=(5, 10), constraints=("safe", "paper"))
    doc = load_results(tmp_path / "m")
    ids = [c["id"] for c in doc["cases"]]
    assert len(ids) == len(set(ids))
    assert set(ids) == {p.id for p in plan_points(spec_of())} | \
        {p.id for p in plan_points(spec_of(tolerances=(0.01,), budgets=(5, 10),
                                           constraints=("paper", "safe")))}
    info = doc["meta"]["tradeoff"]
    assert TradeoffSpec.from_data(info["spec"], "m") == union
    assert info["points"] == len(plan_points(union)) and len(ids) < info["points"]
    assert info["rungs"] == planned_rungs(plan_points(union))
    assert info["tables"] == "merged" and [p["points"] for p in info["parts"]] == \
        [len(plan_points(spec_of())), len(ids) - len(plan_points(spec_of()))]
    assert solves_by_case(tmp_path / "m") == {i: 2 for i in ids}  # each point's rows once
    assert writer.results_path == tmp_path / "m" / "results.json"
    first = json.loads((a / "results.json").read_text())["cases"]
    kept = {c["id"]: c for c in doc["cases"]}
    assert all(kept[c["id"]] == c for c in first)


def test_one_ladder_per_part_merges_to_both(tmp_path):
    a = part(tmp_path / "a", TradeoffSpec(**{**spec_of().__dict__, "ladders": ("tolerance",)}))
    b = part(tmp_path / "b", TradeoffSpec(**{**spec_of().__dict__, "ladders": ("budget",)}))
    merge_tradeoffs([b, a], tmp_path / "m", ["merge"])
    doc = load_results(tmp_path / "m")
    assert TradeoffSpec.from_data(doc["meta"]["tradeoff"]["spec"], "m") == spec_of()
    assert {c["id"] for c in doc["cases"]} == {p.id for p in plan_points(spec_of())}


def test_a_part_without_tables_leaves_the_merge_its_results_only(tmp_path):
    a = part(tmp_path / "a", spec_of())
    b = part(tmp_path / "b", spec_of(budgets=(10,)), with_tables=False)
    merge_tradeoffs([a, b], tmp_path / "m", ["merge"])
    info = load_results(tmp_path / "m")["meta"]["tradeoff"]
    assert info["tables"].startswith("results.json only") and str(b) in info["tables"]
    assert not (tmp_path / "m" / "solves.csv").exists()
    assert not (tmp_path / "m" / "laps.npz").exists()


@pytest.mark.parametrize("change, fragment", [
    ({"laps": 3}, "its laps is 3, not 2"),
    ({"digest": "e" * 64}, "different tracks"),
    ({"machine_cpu": "Another CPU"}, "different machines"),
])
def test_parts_of_other_worlds_or_machines_are_refused(tmp_path, change, fragment):
    a = part(tmp_path / "a", spec_of())
    change = dict(change)
    laps = change.pop("laps", 2)
    b = part(tmp_path / "b", spec_of(budgets=(10,), laps=laps), **change)
    with pytest.raises(ResultsError, match=fragment):
        merge_tradeoffs([a, b], tmp_path / "m", ["merge"])


def test_parts_of_two_machines_merge_when_asked_with_each_machine_said(tmp_path):
    a = part(tmp_path / "a", spec_of())
    b = part(tmp_path / "b", spec_of(budgets=(10,)), machine_cpu="Another CPU")
    merge_tradeoffs([a, b], tmp_path / "m", ["merge"], across_machines=True)
    doc = load_results(tmp_path / "m")
    info = doc["meta"]["tradeoff"]
    assert [p["machine"].split(",")[0] for p in info["parts"]][1] == "Another CPU"
    shared = {s["id"]: s["median_call_ms"] for s in info["across_machines"]}
    flown_by_both = {p.id for p in plan_points(spec_of())} & \
        {p.id for p in plan_points(spec_of(budgets=(10,)))}
    assert set(shared) == flown_by_both and all(len(by) == 2 for by in shared.values())
    assert "2 CPU models" in doc["meta"]["machine"]["cpu"]
    from qpbench.report.tradeoff import write_tradeoff_report

    text = write_tradeoff_report(tmp_path / "m").read_text()
    assert "Call times from more than one machine" in text and "on Another CPU" in text


def test_a_solver_version_differing_from_any_earlier_part_is_refused(tmp_path):
    a = part(tmp_path / "a", spec_of())
    b = part(tmp_path / "b", spec_of(budgets=(10,)))
    c = part(tmp_path / "c", spec_of(budgets=(20,)))
    for path, version in ((b, "1.1.3"), (c, "1.2.0")):  # the first part has no OSQP
        doc = json.loads((path / "results.json").read_text())
        doc["meta"]["solver_versions"]["osqp"] = version
        (path / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ResultsError, match="it flew osqp 1.2.0, an earlier part 1.1.3"):
        merge_tradeoffs([a, b, c], tmp_path / "m", ["merge"])


def test_a_point_flown_differently_by_two_parts_is_refused(tmp_path):
    a = part(tmp_path / "a", spec_of())
    b = part(tmp_path / "b", spec_of(budgets=(10,)))
    doc = json.loads((b / "results.json").read_text())
    lqr = next(c for c in doc["cases"] if c["controller"] == "lqr")
    lqr["laps"][0]["lap_time_s"] += 0.05
    (b / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ResultsError, match=r"flew lqr/.* differently \(lap 1: "):
        merge_tradeoffs([a, b], tmp_path / "m", ["merge"])


def test_bad_merges_are_one_line_and_exit_2(tmp_path, capsys):
    a = part(tmp_path / "a", spec_of())
    b = part(tmp_path / "b", spec_of(budgets=(10,)))
    run = tmp_path / "run"
    meta = metadata(["qpbench"], {})
    ResultsWriter(run, meta, SOLVES_COLUMNS).save()
    out = str(tmp_path / "m")
    one_error(capsys, ["merge", str(a), "--out", out], "two tradeoff directories or more")
    one_error(capsys, ["merge", str(a), str(a), "--out", out], "given twice")
    one_error(capsys, ["merge", str(a), str(b), "--out", str(a)], "is one of the parts")
    one_error(capsys, ["merge", str(a), str(run), "--out", out], "holds no tradeoff")
    one_error(capsys, ["merge", str(a), str(tmp_path / "none"), "--out", out], "cannot read")
    one_error(capsys, ["merge", str(a), str(b)], "--out")
    (b / "laps.npz").write_bytes(b"not a zip")
    one_error(capsys, ["merge", str(a), str(b), "--out", out], "laps.npz is unreadable")


def test_merge_writes_the_report_and_never_replaces_a_run_unasked(tmp_path, capsys):
    from qpbench.cli.main import main

    a = part(tmp_path / "a", spec_of())
    b = part(tmp_path / "b", spec_of(solvers=SOLVERS, budgets=(10,)))
    out = tmp_path / "m"
    assert main(["merge", str(a), str(b), "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "Merged from 2 runs" in report and report.count("`qpbench tradeoff --out") == 2
    assert "merged" in capsys.readouterr().out
    one_error(capsys, ["merge", str(a), str(b), "--out", str(out)], "already holds a run")
    assert main(["merge", str(a), str(b), "--out", str(out), "--overwrite"]) == 0
    assert (out / "solves.csv").exists()
    (b / "solves.csv").unlink()  # merged again without tables: none of the old ones stay
    assert main(["merge", str(a), str(b), "--out", str(out), "--overwrite"]) == 0
    assert not (out / "solves.csv").exists() and (out / "report.md").exists()


LADDER = st.lists(st.sampled_from([0.1, 0.01, 1e-3]), min_size=1, max_size=3, unique=True)
BUDGETS = st.lists(st.sampled_from([5, 10, 20]), min_size=1, max_size=3, unique=True)
PART = st.tuples(st.lists(st.sampled_from(SOLVERS or ["piqp"]), min_size=1, unique=True),
                 st.lists(st.sampled_from(["paper", "safe"]), min_size=1, unique=True),
                 LADDER, BUDGETS, st.frozensets(st.integers(0, 20), max_size=3))


@settings(max_examples=25, deadline=None)
@given(st.lists(PART, min_size=2, max_size=4))
def test_any_parts_merge_to_each_point_once_within_the_united_grid(parts):
    with tempfile.TemporaryDirectory() as tmp:
        dirs, flown = [], {}
        for number, (solvers, constraints, tolerances, budgets, gaps) in enumerate(parts):
            spec = spec_of(solvers, constraints, tolerances, budgets)
            planned = plan_points(spec)
            drop = {planned[i].id for i in gaps if i < len(planned)}
            dirs.append(part(Path(tmp) / str(number), spec, drop=drop))
            for p in planned:
                if p.id not in drop:
                    flown.setdefault(p.id, case_of(p))
        merge_tradeoffs(dirs, Path(tmp) / "m", ["merge"])
        doc = load_results(Path(tmp) / "m")
        union = TradeoffSpec.from_data(doc["meta"]["tradeoff"]["spec"], "m")
        grid = {p.id for p in plan_points(union)}
        ids = [c["id"] for c in doc["cases"]]
        assert len(ids) == len(set(ids)) and set(ids) == set(flown) <= grid
        assert {c["id"]: c for c in doc["cases"]} == flown
        assert list(union.tolerances) == sorted(union.tolerances, reverse=True)
        assert set(union.budgets) == {b for p in parts for b in p[3]}
        assert solves_by_case(Path(tmp) / "m") == {i: 2 for i in ids}


@pytest.mark.slow
def test_a_merged_map_resumes_to_fly_what_no_part_flew(tmp_path, capsys):
    from qpbench.cli.main import main

    common = ["tradeoff", "--solvers", "piqp", "--reference", "piqp", "--track", "loop",
              "--laps", "1", "--jobs", "1"]
    assert main([*common, "--tolerances", "0.1", "--budgets", "3", "--out",
                 str(tmp_path / "a")]) == 0
    assert main([*common, "--tolerances", "0.01", "--budgets", "3", "--out",
                 str(tmp_path / "b")]) == 0
    whole = load_results(tmp_path / "b")
    assert main(["merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out",
                 str(tmp_path / "m")]) == 0
    doc = json.loads((tmp_path / "m" / "results.json").read_text())
    assert len(doc["cases"]) == 5 and doc["meta"]["tradeoff"]["points"] == 5
    gone = next(c for c in doc["cases"] if c["profile"] == "tol=0.01")
    doc["cases"] = [c for c in doc["cases"] if c is not gone]
    (tmp_path / "m" / "results.json").write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["tradeoff", "--resume", str(tmp_path / "m"), "--jobs", "1"]) == 0
    assert "1 of 5 points to fly" in capsys.readouterr().out
    again = next(c for c in load_results(tmp_path / "m")["cases"] if c["id"] == gone["id"])
    before = next(c for c in whole["cases"] if c["id"] == gone["id"])
    assert [lap["lap_time_s"] for lap in again["laps"]] == \
        [lap["lap_time_s"] for lap in before["laps"]]
    assert again["solves"]["iterations"] == before["solves"]["iterations"]
