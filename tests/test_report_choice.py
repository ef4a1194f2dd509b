"""The solver choice as the report states it: every solver in every ranking, with evidence.

Built from the stored small run (``tests/data/small-run``, its README says how it was made),
edited where a test needs a case the run did not have.
"""

import json

import numpy as np
import pytest

from qpbench.cli.main import main
from qpbench.report import figures, lap_figures
from qpbench.report.choice import tie_margin
from qpbench.report.palette import solver_colour
from qpbench.report.realtime import BUDGETS_MS, shares
from qpbench.run.cases import plan_cases
from qpbench.run.replays import replay_cases, replay_files


def report(run_dir) -> str:
    assert main(["report", str(run_dir)]) == 0
    return (run_dir / "report.md").read_text()


def results(run_dir) -> dict:
    return json.loads((run_dir / "results.json").read_text())


def edit(run_dir, name, change):
    path = run_dir / name
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def case(doc, case_id):
    return next(c for c in doc["cases"] if c["id"] == case_id)


def section(text, heading):
    start = text.index(heading)
    end = text.find("\n## ", start + len(heading))
    return text[start:] if end < 0 else text[start:end]


# --- rankings: every solver, why it is out, ratios, trade-offs --------------------------------

def test_every_solver_is_in_every_ranking_with_why_it_is_out(run_dir):
    text = report(run_dir)
    choice = section(text, "## Which solver for this problem")
    for group in ("### MPC, `safe` constraints", "### LMPC, `safe` constraints"):
        block = choice[choice.index(group):].split("\n### ")[0]
        rows = [line for line in block.splitlines() if line.startswith("| mpc/")
                or line.startswith("| lmpc/")]
        assert {r.split(" | ")[0][2:].split("/")[1] for r in rows} == {"piqp", "osqp"}
    doc = results(run_dir)
    osqp = case(doc, "mpc/osqp/hot/default/safe")["solves"]
    rate = 1 - osqp["failed"] / osqp["count"]
    top = max(osqp["failures_by_reason"], key=osqp["failures_by_reason"].get)
    assert "| mpc/osqp/hot/default/safe | no |" in choice
    assert (f"{rate:.1%} of solves accepted, needs 99%; mostly {top} "
            f"({osqp['failures_by_reason'][top]} of {osqp['count']})") in choice
    assert "**Fastest eligible: mpc/piqp/hot/default/safe**" in choice
    assert "**Most accurate eligible: lmpc/piqp/hot/default/safe**" in choice


def test_ratios_are_to_the_best_of_the_group(run_dir):
    doc = results(run_dir)
    piqp, osqp = (case(doc, f"lmpc/{s}/hot/default/safe") for s in ("piqp", "osqp"))
    ratio = osqp["solves"]["call_ms"]["median"] / piqp["solves"]["call_ms"]["median"]
    lap = osqp["laps"][-1]["lap_time_s"] / piqp["laps"][-1]["lap_time_s"]
    row = next(line for line in report(run_dir).splitlines()
               if line.startswith("| lmpc/osqp/hot/default/safe | no |"))
    assert f"({ratio:.2f})" in row and f"({lap:.2f})" in row
    best = next(line for line in report(run_dir).splitlines()
                if line.startswith("| lmpc/piqp/hot/default/safe | yes |"))
    assert best.count("(1.00)") == 2


def test_trade_offs_are_said_in_words_with_their_figures(run_dir):
    doc = results(run_dir)
    piqp, osqp = (case(doc, f"mpc/{s}/hot/default/safe") for s in ("piqp", "osqp"))
    fast = piqp["solves"]["call_ms"]["median"] / osqp["solves"]["call_ms"]["median"]
    slower = osqp["laps"][-1]["lap_time_s"] - piqp["laps"][-1]["lap_time_s"]
    text = report(run_dir)
    line = next(x for x in text.splitlines() if x.startswith("- osqp (mpc/osqp"))
    assert f"is {fast:.1f}x faster per call" in line
    assert f"its last lap is {slower:.2f} s slower" in line
    replay = json.loads((run_dir / "replay-lmpc.json").read_text())
    sub = next(e for e in replay["entries"] if e["id"] == "osqp/hot/default")
    lmpc = next(x for x in text.splitlines() if x.startswith("- osqp (lmpc/osqp"))
    assert (f"on the replayed QPs its answers sit a median "
            f"{sub['suboptimality']['median']:.3g} steps of lap time above the optimum") in lmpc


def test_no_eligible_case_is_said_and_every_case_still_listed(run_dir):
    def fail_piqp(doc):
        for c in doc["cases"]:
            if c["solver"] == "piqp" and c["controller"] == "lmpc":
                c["solves"]["failed"] = c["solves"]["count"]
    edit(run_dir, "results.json", fail_piqp)
    block = section(report(run_dir), "### LMPC, `safe` constraints")
    assert "**No case is eligible**" in block
    assert "| lmpc/piqp/hot/default/safe | no |" in block
    assert "| lmpc/osqp/hot/default/safe | no |" in block


# --- the real-time verdict -----------------------------------------------------------------------

def test_real_time_is_a_verdict_against_the_budget(run_dir):
    doc = results(run_dir)
    osqp = case(doc, "lmpc/osqp/hot/default/safe")["solves"]
    worst = osqp["call_ms"]["max"]
    text = report(run_dir)
    rt = section(text, "## Real time")
    assert (f"missed on {osqp['deadline_misses']} of {osqp['count']} steps, the worst by "
            f"{worst - 50:.1f} ms ({worst:.1f} ms)") in rt
    assert "| mpc/piqp/hot/default/safe | 50 | met on every step" in rt
    assert "p99.9 ms | <= 1 ms | <= 2 ms | <= 5 ms | <= 10 ms | <= 20 ms | <= 50 ms |" in rt


def test_no_solver_meeting_the_budget_is_said(run_dir):
    def over(doc):
        for c in doc["cases"]:
            if c["solver"]:
                c["solves"]["deadline_misses"] = 3
    edit(run_dir, "results.json", over)
    text = report(run_dir)
    assert "No solver meets the budget on every step of every case." in text
    assert "**no case meets it on every step**; the closest is" in text


def test_a_set_budget_replaces_the_sampling_period(run_dir):
    def budget(doc):
        for c in doc["cases"]:
            c["solves"].update(budget_ms=5.0, budget_misses=0 if c["solver"] == "piqp" else 9)
    edit(run_dir, "results.json", budget)
    text = report(run_dir)
    assert "- **Real time** (5 ms budget): met on every step by mpc/piqp" in text
    assert "| mpc/osqp/hot/default/safe | 5 | missed on 9 of" in text


def test_shares_under_budgets_count_the_steps():
    times = np.array([0.5, 1.5, 3.0, 30.0, 60.0])
    assert shares(times) == [0.2, 0.4, 0.6, 0.6, 0.6, 0.8]
    assert len(BUDGETS_MS) == 6 and BUDGETS_MS[-1] == 50.0


# --- the tie margin, best of repeats ----------------------------------------------------------

def test_the_tie_margin_is_the_measured_spread_of_the_repeats(run_dir):
    replays = [json.loads((run_dir / n).read_text()) for n in ("replay.json", "replay-lmpc.json")]
    spread = max(e["repeat_spread"] for r in replays for e in r["entries"])
    margin, words = tie_margin(replays)
    assert margin == spread and f"Tie margin {spread:.1%}" in words
    text = report(run_dir)
    assert f"Tie margin {spread:.1%}: the largest spread" in text
    assert "within about 10 %" not in text
    assert "best of repeats, median ms" in text


def test_one_repeat_measures_no_margin_and_shows_no_best_of_repeats(run_dir):
    def one(doc):
        doc["meta"]["repeats"] = 1
        for e in doc["entries"]:
            e.update(repeats=1, repeat_spread=0.0)
    for name in ("replay.json", "replay-lmpc.json"):
        edit(run_dir, name, one)
    text = report(run_dir)
    assert "this run measured no timing spread" in text
    assert "best of repeats" not in text.lower().replace("no tie margin", "")
    assert tie_margin([json.loads((run_dir / "replay.json").read_text())])[0] is None


# --- open-loop evidence -------------------------------------------------------------------------

def test_the_lmpc_lap_is_replayed_and_its_reference_named(run_dir):
    text = report(run_dir)
    openloop = section(text, "## Open loop")
    assert "### `mpc/piqp/hot/default/safe`, lap 1" in openloop
    assert "### `lmpc/piqp/hot/default/safe`, lap 1" in openloop
    meta = json.loads((run_dir / "replay-lmpc.json").read_text())["meta"]
    assert meta["reference_contestant"] is True
    assert f"Reference: piqp {meta['reference_version']} at the `high` profile" in openloop
    assert "**piqp is also a contestant**" in openloop
    sizes = meta["sizes"]
    assert (f"{sizes['variables']} variables, {sizes['rows']} rows, {sizes['nnz_P']} stored "
            f"nonzeros in P (upper triangle), {sizes['nnz_A']} in A") in openloop


def test_u0_error_is_on_the_scale_of_the_input_bounds(run_dir):
    replay = json.loads((run_dir / "replay-lmpc.json").read_text())
    worst = next(e for e in replay["entries"] if e["id"] == "osqp/hot/default")["u0_error"]["max"]
    row = next(line for line in section(report(run_dir), "### `lmpc/").splitlines()
               if line.startswith("| osqp/hot/default |"))
    assert f"| {100 * worst / 5.0:.3f} % |" in row


def test_the_replayed_case_does_not_depend_on_the_order_of_solvers():
    for order in (["osqp", "piqp", "clarabel"], ["clarabel", "piqp", "osqp"], ["piqp", "osqp"]):
        cases = plan_cases(["lqr", "mpc", "lmpc"], order, ["cold", "hot"], ["low", "default"],
                           ["safe", "paper"], "loop")
        chosen = [p.case.id for p in replay_cases(cases)]
        assert chosen == ["mpc/piqp/hot/default/paper", "lmpc/piqp/hot/default/paper"]
    no_reference = plan_cases(["mpc"], ["qpsolvers", "osqp"], ["hot"], ["default"], ["safe"], "l")
    assert [p.case.solver for p in replay_cases(no_reference)] == ["osqp"]
    plans = replay_cases(plan_cases(["lmpc"], ["osqp"], ["hot"], ["default"], ["safe"], "l"))
    assert [(p.trace_name, p.stem) for p in plans] == [("lmpc.trace.npz", "replay-lmpc")]
    assert {"mpc.trace.npz", "replay.json", "replay-lmpc.csv"} <= set(replay_files())


# --- failures, harness, load, limitations ------------------------------------------------------

def test_failures_by_reason_with_the_longest_streak(run_dir):
    doc = results(run_dir)
    c = case(doc, "lmpc/osqp/hot/default/safe")
    by = c["solves"]["failures_by_reason"]
    reasons = sorted({k for x in doc["cases"] for k in x["solves"].get("failures_by_reason", {})})
    streak = max(lap["max_failure_streak"] for lap in c["laps"])
    table = section(report(run_dir), "## Failures by reason")
    cells = " | ".join(str(by.get(r, 0)) for r in reasons)
    assert (f"| lmpc/osqp/hot/default/safe | {c['solves']['count']} | {c['solves']['failed']} | "
            f"{cells} | {streak} |") in table


def test_harness_overhead_keeps_the_first_step_apart_with_wall_time_and_load(run_dir):
    import csv
    rows = [r for r in csv.DictReader((run_dir / "solves.csv").open())
            if r["case"] == "mpc/piqp/hot/default/safe"]
    first = float(rows[0]["overhead_ns"]) / 1e6
    later = np.array([float(r["overhead_ns"]) for r in rows[1:]]) / 1e6
    clock = case(results(run_dir), "mpc/piqp/hot/default/safe")["clock"]
    table = section(report(run_dir), "## Harness cost")
    assert (f"| {first:.2f} | {np.median(later):.3f} / {np.quantile(later, 0.99):.3f} / "
            f"{later.max():.2f} | {clock['wall_s']:.1f} | {clock['load_start'][0]:.2f} / "
            f"{clock['load_end'][0]:.2f} |") in table


def test_a_damaged_clock_shows_as_unknown_not_a_crash(run_dir):
    edit(run_dir, "results.json",
         lambda d: d["cases"][1].update(clock={"wall_s": "slow", "load_start": [1.0]}))
    row = next(line for line in section(report(run_dir), "## Harness cost").splitlines()
               if line.startswith(f"| {results(run_dir)['cases'][1]['id']} |"))
    assert row.endswith("| - | - / - |")


def test_known_limitations_are_listed(run_dir):
    limits = section(report(run_dir), "## Known limitations")
    assert "first LMPC lap" in limits and "reference solver" in limits
    assert len([line for line in limits.splitlines() if line.startswith("- ")]) >= 5


# --- figures: every solver, one colour each, the tube ------------------------------------------

def test_every_solver_has_one_colour_whatever_the_order():
    a = lap_figures.solver_colours(["osqp", "piqp", None])
    b = lap_figures.solver_colours(["piqp", None, "osqp", "piqp"])
    assert a == b and a["osqp"] != a["piqp"] and a[None] == lap_figures.LQR_COLOUR


@pytest.fixture
def drawn(monkeypatch):
    """The figures drawn, kept instead of written."""
    kept = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path: kept.setdefault(path.name, fig)
                        and path)
    return kept


def test_figures_show_every_solver_in_its_colour(run_dir, drawn):
    report(run_dir)
    colours = lap_figures.solver_colours(["piqp", "osqp"])
    assert {"track.png", "deviation.png", "speed.png", "accuracy_time.png",
            "calls_per_lap.png", "calls_along_lap.png"} <= set(drawn)
    deviation = drawn["deviation.png"]
    assert [ax.get_title() for ax in deviation.axes[:3]] == ["LQR", "MPC", "LMPC"]
    for ax in deviation.axes[1:3]:
        by_label = {line.get_label(): line.get_color() for line in ax.get_lines()
                    if not line.get_label().startswith("_")}
        for solver in ("piqp", "osqp"):
            label = next(k for k in by_label if solver in k)
            assert by_label[label] == colours[solver]
    speed = {line.get_label(): line.get_color() for ax in drawn["speed.png"].axes
             for line in ax.get_lines()}
    assert speed["lmpc lap 1 osqp safe"] == colours["osqp"]


def test_the_excursion_figure_draws_each_lmpc_lap_outside_the_tube(run_dir, drawn):
    def outside(doc):  # the stored run never left the tube: make one lap of one case leave it
        case(doc, "lmpc/osqp/hot/default/safe")["laps"][0]["max_track_violation_m"] = 0.75
    edit(run_dir, "results.json", outside)
    text = report(run_dir)
    assert "figures/excursion.png" in text and "largest excursion outside the tube" in text
    doc = results(run_dir)
    lines = {line.get_label(): line for line in drawn["excursion.png"].axes[0].get_lines()}
    lmpc = [c for c in doc["cases"] if c["controller"] == "lmpc"]
    assert set(lines) == {c["id"] for c in lmpc}
    for c in lmpc:
        line = lines[c["id"]]
        assert list(line.get_ydata()) == [lap["max_track_violation_m"] for lap in c["laps"]]
        assert line.get_color() == solver_colour(c["solver"])
    assert max(lines["lmpc/osqp/hot/default/safe"].get_ydata()) == 0.75


def test_fig1_draws_the_tube_its_margin_and_equal_axes(run_dir, drawn):
    report(run_dir)
    ax = drawn["track.png"].axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert "tube edges" in labels and "safe margin (0.5 m)" in labels
    assert {"mpc piqp safe", "mpc osqp safe", "lmpc lap 1 piqp safe",
            "lmpc lap 1 osqp safe", "lqr"} <= set(labels)
    spans = [np.ptp(getattr(ax, f"get_{k}lim")()) for k in "xyz"]
    assert np.allclose(spans, spans[0])
    assert sum(line.get_color() == "0.6" for line in ax.get_lines()) == 8  # 4 + 4 corners


# --- the verdict in words ----------------------------------------------------------------------

def _in_short(text, group):
    block = text[text.index(group):].split("\n### ")[0].split("\n## ")[0]
    (line,) = [li for li in block.splitlines() if li.startswith("- **In short**")]
    return line


def test_in_short_picks_the_eligible_solver_and_names_the_faster_one_that_is_out(run_dir):
    line = _in_short(report(run_dir), "### MPC, `safe` constraints")
    assert "pick **piqp**, the only eligible solver" in line
    assert "met the 50 ms budget on every step" in line
    assert "osqp is 1.8x faster per call but out: 0.2% of solves accepted" in line


def test_in_short_says_when_no_solver_can_be_recommended(run_dir):
    def all_fail(doc):
        for c in doc["cases"]:
            if c["controller"] == "lmpc":
                c["solves"]["failed"] = c["solves"]["count"]
    edit(run_dir, "results.json", all_fail)
    line = _in_short(report(run_dir), "### LMPC, `safe` constraints")
    assert "no solver here can be recommended as run" in line and "pick" not in line


def test_in_short_splits_speed_from_accuracy_when_two_solvers_differ(run_dir):
    def osqp_eligible_and_fast(doc):
        c = case(doc, "lmpc/osqp/hot/default/safe")
        c["solves"]["failed"] = 0
        c["laps"][-1]["lap_time_s"] = case(doc, "lmpc/piqp/hot/default/safe")["laps"][-1][
            "lap_time_s"]
        c["solves"]["call_ms"]["median"] = 1.0
    edit(run_dir, "results.json", osqp_eligible_and_fast)
    line = _in_short(report(run_dir), "### LMPC, `safe` constraints")
    assert "pick **osqp**, the fastest eligible; **piqp** is the most accurate" in line
