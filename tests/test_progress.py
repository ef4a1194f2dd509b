"""What a person sees while a run flies: lines that fit the terminal, and an honest ETA."""

import io
import re
from types import SimpleNamespace

import pytest
from rich.console import Console

from qpbench.cli.progress import MIN_ID, CaseClock, RunProgress, abbreviate, status_line

ID = "lmpc/piqp/hot/default/paper"
LONG = "lmpc/qpsolvers:osqp/warm/high/safe/condensed/L4/nonlinear"
LAST = "36.90 s, 0.000 m out"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


@pytest.mark.parametrize("width", [30, 40, 60, 72, 80, 100, 160])
@pytest.mark.parametrize("case_id", [ID, LONG, "lqr"])
def test_a_line_never_runs_past_the_width(width, case_id):
    line = status_line(case_id, 12, 30, 83.0, 190.0, LAST, width)
    assert len(line) <= width
    assert "12/30 laps" in line  # the lap count is never dropped


def test_at_80_columns_the_laps_the_time_flown_and_the_time_left_all_show():
    line = status_line(ID, 12, 30, 83.0, 190.0, LAST, 79)
    assert line.startswith(ID + " ")
    assert "12/30 laps" in line and "0:01:23" in line and "0:03:10 left" in line


def test_the_least_useful_column_goes_first():
    wide = status_line(ID, 12, 30, 83.0, 190.0, LAST, 120)
    assert "━" in wide and LAST in wide  # everything, with a bar
    no_bar = status_line(ID, 12, 30, 83.0, 190.0, LAST, 82)
    assert "━" not in no_bar and LAST in no_bar
    cut = status_line(ID, 12, 30, 83.0, 190.0, LAST, 76)
    assert cut.endswith("…") and "36.90 s" in cut  # the last lap, cut
    no_last = status_line(ID, 12, 30, 83.0, 190.0, LAST, 62)
    assert no_last == f"{ID} 12/30 laps 0:01:23 0:03:10 left"
    short_id = status_line(ID, 12, 30, 83.0, 190.0, LAST, 45)
    assert "0:01:23" in short_id and "0:03:10 left" in short_id and "…" in short_id
    no_flown = status_line(ID, 12, 30, 83.0, 190.0, LAST, 36)
    assert "0:01:23" not in no_flown and "0:03:10 left" in no_flown


def test_a_long_id_keeps_its_head_and_its_last_part():
    short = abbreviate(LONG, 30)
    assert len(short) == 30 and short.startswith("lmpc/") and short.endswith("/nonlinear")
    assert len(abbreviate(LONG, MIN_ID)) == MIN_ID


def test_the_time_left_comes_from_the_first_lap_on_and_counts_down():
    clock = CaseClock(laps=30, start=100.0)
    assert clock.left(110.0) is None  # no lap flown yet
    clock.lap(1, 160.0, "56.05 s")  # 60 s for the first lap, 29 to go
    assert clock.left(160.0) == pytest.approx(29 * 60.0)
    assert clock.left(190.0) == pytest.approx(29 * 60.0 - 30.0)
    clock.lap(30, 2000.0, "36.90 s")
    assert clock.left(2000.0) is None
    assert status_line(ID, 30, 30, 1900.0, None, "", 80).endswith("30/30 laps 0:31:40 done")


def test_a_case_flown_again_from_its_first_lap_is_timed_afresh():
    clock = CaseClock(laps=30, start=0.0)
    clock.lap(1, 60.0, "")
    clock.lap(2, 120.0, "")
    clock.lap(1, 500.0, "")  # a hang: flown again guarded, its laps counted from 1
    assert clock.left(500.0) is None  # no lap timed since
    clock.lap(2, 580.0, "")
    assert clock.left(580.0) == pytest.approx(28 * 80.0)


def test_a_case_waiting_for_a_worker_starts_when_an_earlier_one_ends():
    now = [0.0]
    progress = RunProgress(quiet=False, terminal=False, clock=lambda: now[0], slots=2)
    cases = [SimpleNamespace(id=f"lmpc/s{i}") for i in range(3)]
    lap = SimpleNamespace(lap_time_s=40.0, max_excursion_m=0.0)
    callbacks = [progress.case(c, 10) for c in cases]  # --jobs 2: all handed over at once
    clocks = [cb.clock for cb in callbacks]
    assert [c.start for c in clocks] == [0.0, 0.0, None]
    now[0] = 50.0
    progress.finished(cases[0])
    assert clocks[2].start == 50.0
    now[0] = 70.0
    callbacks[2](cases[2], lap, 1)
    assert clocks[2].left(70.0) == pytest.approx(9 * 20.0)  # its lap took 20 s, not 70
    now[0] = 90.0
    progress.finished(cases[1])
    assert clocks[1].elapsed(500.0) == 90.0  # its time stops when it ends


def test_the_live_lines_fit_an_80_column_terminal():
    out = io.StringIO()
    console = Console(file=out, width=80, force_terminal=True, color_system=None)
    ticks = iter(float(t) for t in range(0, 1000, 7))
    progress = RunProgress(quiet=False, terminal=True, clock=lambda: next(ticks),
                           console=console)
    lap = SimpleNamespace(lap_time_s=36.9, max_excursion_m=0.0)
    with progress.running():
        for case_id in (ID, LONG):
            case = SimpleNamespace(id=case_id)
            progress.case(case, 30)(case, lap, 12)
    lines = [ANSI.sub("", line) for line in out.getvalue().replace("\r", "\n").splitlines()]
    shown = [line for line in lines if "12/30 laps" in line]
    assert shown and all(len(line) <= 80 for line in shown)
    assert any(line.startswith(ID) and " left" in line for line in shown)
