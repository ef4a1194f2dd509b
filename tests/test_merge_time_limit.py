"""A merge where one part's point stopped at its time limit (issue 32, class 5).

Two parts share the reference point; in one it stopped at its wall-clock limit after its
first lap (``timeout``: the machine's speed, not the flight), in the other it flew every
lap. The merge keeps the flight that went further, with its tables, in either order, and
still refuses a timed-out flight whose laps are not the other's first ones.
"""

import json

import pytest
import test_tradeoff_merge as hand
from support import one_error

from qpbench.results.files import load_results
from qpbench.run.tradeoff import plan_points
from qpbench.run.tradeoff_merge import merge_tradeoffs

pytestmark = hand.pytestmark


def _stopped_at_its_limit(out, point_id, laps=1):
    """Make ``point_id`` of the part in ``out`` a flight stopped after ``laps`` laps."""
    path = out / "results.json"
    doc = json.loads(path.read_text())
    case = next(c for c in doc["cases"] if c["id"] == point_id)
    case.update(status="timeout", error="no end within 600 s: the worker was killed after "
                f"{laps} lap(s)", laps=case["laps"][:laps])
    path.write_text(json.dumps(doc))
    return case


@pytest.fixture
def parts(tmp_path):
    a = hand.part(tmp_path / "a", hand.spec_of(tolerances=(0.1,)))
    b = hand.part(tmp_path / "b", hand.spec_of(tolerances=(0.01,)))
    shared = next(p.id for p in plan_points(hand.spec_of()) if p.axis == "reference")
    return a, b, shared


@pytest.mark.parametrize("order", ["timed-out part first", "timed-out part last"])
def test_the_flight_that_went_further_is_kept(parts, tmp_path, order):
    a, b, shared = parts
    _stopped_at_its_limit(a, shared)
    full = next(c for c in load_results(b)["cases"] if c["id"] == shared)
    listed = [a, b] if order == "timed-out part first" else [b, a]
    merge_tradeoffs(listed, tmp_path / "m", ["merge"])
    doc = load_results(tmp_path / "m")
    kept = [c for c in doc["cases"] if c["id"] == shared]
    assert kept == [full]  # once, and the finished flight
    by_part = {p["dir"]: set(p["cases"]) for p in doc["meta"]["tradeoff"]["parts"]}
    assert shared in by_part[str(b)] and shared not in by_part[str(a)]
    assert hand.solves_by_case(tmp_path / "m")[shared] == 2  # its rows once, from b


def test_a_timed_out_flight_must_be_the_start_of_the_other(parts, tmp_path, capsys):
    a, b, shared = parts
    case = _stopped_at_its_limit(a, shared)
    path = a / "results.json"
    doc = json.loads(path.read_text())
    next(c for c in doc["cases"] if c["id"] == shared)["laps"][0]["lap_time_s"] += 0.05
    path.write_text(json.dumps(doc))
    assert case["status"] == "timeout"
    one_error(capsys, ["merge", str(a), str(b), "--out", str(tmp_path / "m")],
              f"flew {shared} differently (lap 1:")
