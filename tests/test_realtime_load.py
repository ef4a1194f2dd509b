"""The report's timing verdicts carry the load they were measured under (``clock``)."""

import pytest

from qpbench.report import choice, realtime
from qpbench.report.verdict import _budget_words


def _case(cid, load_start=(3.0, 2.5, 2.0), load_end=(3.14, 2.6, 2.1), misses=0, worst=11.7,
          median=2.1):
    clock = None if load_start is None else {"wall_s": 10.0, "load_start": list(load_start),
                                             "load_end": list(load_end)}
    return {"id": cid, "solver": cid.split("/")[1], "status": "ok", "clock": clock,
            "solves": {"count": 100, "deadline_misses": misses,
                       "call_ms": {"max": worst, "median": median}}}


def test_a_verdict_ends_with_the_load_it_was_measured_under():
    assert realtime.verdict(_case("mpc/piqp")) == \
        "met on every step (worst 11.7 ms), at load 3.0 to 3.1"
    missed = _case("mpc/osqp", misses=9, worst=62.5, load_start=(7.9,), load_end=(7.94,))
    assert realtime.verdict(missed) == \
        "missed on 9 of 100 steps, the worst by 12.5 ms (62.5 ms), at load 7.9"


def test_a_case_without_a_clock_says_its_load_was_not_recorded():
    assert realtime.verdict(_case("mpc/piqp", load_start=None)).endswith("load not recorded")
    broken = _case("mpc/piqp")
    broken["clock"] = {"wall_s": "soon"}
    assert realtime.load(broken) is None


def test_the_group_line_and_the_short_verdict_name_each_load():
    group = [_case("mpc/piqp"), _case("mpc/osqp", load_start=(7.9,), load_end=(8.2,))]
    line = realtime.group_verdict(group, {})
    assert "mpc/piqp (at load 3.0 to 3.1), mpc/osqp (at load 7.9 to 8.2)" in line
    assert _budget_words(group[1]) == "it met the 50 ms budget on every step (at load 7.9 to 8.2)"


def test_two_call_times_measured_under_different_loads_say_so():
    fast, slow = _case("mpc/osqp", median=1.15), _case("mpc/piqp", load_start=(7.9,),
                                                       load_end=(8.2,))
    words = choice._speed_words(fast, slow, None)
    assert words.endswith("(median 1.15 ms against 2.10 ms; at load 3.0 to 3.1 and load 7.9 "
                          "to 8.2)")
    assert "load" not in choice._speed_words(fast, _case("mpc/piqp"), None)


@pytest.mark.parametrize("cores, loaded", [(2, True), (4, False), (None, False)])
def test_the_section_marks_cases_that_ran_on_more_processes_than_cores(cores, loaded):
    lines = "\n".join(realtime.realtime_section([_case("mpc/piqp")], {}, cores))
    assert ("**Loaded**: mpc/piqp ended with more runnable processes" in lines) is loaded
    assert "1-minute load average when the case started and ended" in lines
