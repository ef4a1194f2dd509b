"""Traces: record, save, load, replay, export; and runs that repeat exactly."""

import csv
import io
import json
import zipfile

import numpy as np
import pytest
import qpsolvers
from test_condensed_varying import drone, lap_steps

from formulations.condensed_varying import VaryingCondensedForm
from qpbench.cli.main import main
from qpbench.control.receding import RecedingController
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import TraceError
from qpbench.measure.replay import Reference, reference, replay
from qpbench.measure.replay_summary import ReplayRow, performance_profile
from qpbench.measure.residuals import ResidualChecker
from qpbench.measure.trace import TraceRecorder, export_qp, load_qp, load_trace
from qpbench.solvers import available, make_backend
from qpbench.solvers.forms import build_form, replay_form
from qpbench.world.track_file import load_track

STEPS = 25


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


@pytest.fixture(scope="module")
def recorded(world, tmp_path_factory):
    """25 closed-loop LMPC steps with PIQP, recorded; the controller's own records."""
    lap = world.lqr_lap
    form = ConstraintForm.named("safe")
    params = world.lmpc_parameters(world.lmpc(form), lap, form)
    recorder = TraceRecorder(params.formulation.qp)
    controller = RecedingController(params, make_backend("piqp", params.formulation.qp),
                                    recorder=recorder)
    x = lap.log.x[0]
    for _ in range(STEPS):
        x = world.model.step(x, controller.control(x))
    path = tmp_path_factory.mktemp("trace") / "lmpc.npz"
    recorder.save(path, {"id": "lmpc/piqp/hot/default/safe"})
    return path, recorder, [r._asdict() for r in controller.records]


def test_a_trace_holds_the_exact_sequence(recorded):
    path, recorder, _ = recorded
    trace = load_trace(path)
    assert len(trace) == STEPS and trace.case["id"] == "lmpc/piqp/hot/default/safe"
    qp = trace.qp()
    assert qp.layout == recorder.qp.layout
    for a, b in ((qp.P, recorder.qp.P), (qp.A, recorder.qp.A)):
        assert np.array_equal(a.indices, b.indices) and np.array_equal(a.indptr, b.indptr)
    for k in range(STEPS):
        got, want = trace.update(k), recorder.updates[k]
        for name in ("q", "l", "u", "A_values"):
            assert np.array_equal(getattr(got, name), getattr(want, name))
        hint, kept = trace.hint(k), recorder.hints[k]
        assert (hint is None) == (kept is None)
        if hint is not None:
            assert np.array_equal(hint.x, kept.x) and np.array_equal(hint.y, kept.y)
    assert trace.hint(0) is not None  # LMPC starts from the previous lap's own steps
    # PIQP takes no hint, but a recorder does: every step's hint is made and kept
    assert all(hint is not None for hint in recorder.hints)


def test_replay_repeats_the_closed_loop_solves(recorded):
    path, _, records = recorded
    trace = load_trace(path)
    ref = reference(trace)
    rows, summary = replay(trace, ref, "piqp", "hot", "default", repeats=2)
    assert len(rows) == 2 * STEPS and summary["solves"] == 2 * STEPS
    by_step = [r for r in rows if r[1] == 0]
    assert [r[4] for r in by_step] == [r["iterations"] for r in records]  # same iterations
    np.testing.assert_allclose([r[9] for r in by_step], [r["objective"] for r in records],
                               rtol=1e-12)
    assert summary["success_rate"] == 1.0 and summary["objective_error"]["max"] < 1e-6
    assert len(summary["repeat_medians_ms"]) == 2 and summary["first_call_ms"]["n"] == 2
    assert summary["call_ms"]["n"] == 2 * (STEPS - 1)  # first solves kept apart
    # best of repeats: one figure per QP, the faster of its two calls
    best = summary["best_call_ms"]
    assert best["n"] == STEPS - 1 and summary["repeats"] == 2
    calls = {(r[0], r[1]): r[8] / 1e6 for r in rows if r[0] > 0}
    fastest = [min(calls[k, 0], calls[k, 1]) for k in range(1, STEPS)]
    assert best["median"] == pytest.approx(float(np.median(fastest)))
    assert best["max"] <= summary["call_ms"]["max"]


def test_replay_interleaves_the_repeats_of_every_combination(recorded, tmp_path, monkeypatch):
    import qpbench.measure.replay as replay_module

    order = []
    real = replay_module.ReplayPass.solve

    def logged(self, steps):
        order.append((self.backend.name, self.backend.mode, self.repeat, steps.start))
        return real(self, steps)

    monkeypatch.setattr(replay_module, "CHUNK", 10)
    monkeypatch.setattr(replay_module.ReplayPass, "solve", logged)
    assert main(["replay", str(recorded[0]), "--solvers", "piqp,osqp", "--modes", "cold,hot",
                 "--repeats", "2", "--out", str(tmp_path)]) == 0
    combos = [("piqp", "cold"), ("piqp", "hot"), ("osqp", "cold"), ("osqp", "hot")]
    assert order == [(*c, r, start) for r in range(2) for start in (0, 10, 20) for c in combos]
    doc = json.loads((tmp_path / "replay.json").read_text())
    assert [e["id"] for e in doc["entries"]] == [f"{s}/{m}/default" for s, m in combos]
    assert all(e["repeats"] == 2 and e["solves"] == 2 * STEPS for e in doc["entries"])
    lines = (tmp_path / "replay.csv").read_text().splitlines()
    assert len(lines) == 1 + 4 * 2 * STEPS
    steps = [int(line.split(",")[1]) for line in lines[1:1 + 2 * STEPS]]
    assert steps == list(range(STEPS)) * 2  # each pass in order, whatever the turns


def test_an_interrupted_replay_keeps_the_turns_it_finished(recorded, tmp_path, monkeypatch):
    import qpbench.measure.replay as replay_module

    real = replay_module.ReplayPass.solve

    def interrupted(self, steps):
        if steps.start >= 20:
            raise KeyboardInterrupt
        return real(self, steps)

    monkeypatch.setattr(replay_module, "CHUNK", 10)
    monkeypatch.setattr(replay_module, "WRITE_EVERY_S", 0.0)
    monkeypatch.setattr(replay_module.ReplayPass, "solve", interrupted)
    assert main(["replay", str(recorded[0]), "--solvers", "piqp,osqp", "--modes", "hot",
                 "--repeats", "1", "--out", str(tmp_path)]) != 0
    doc = json.loads((tmp_path / "replay.json").read_text())
    assert [(e["id"], e["solves"]) for e in doc["entries"]] == [
        ("piqp/hot/default", 20), ("osqp/hot/default", 20)]


def test_replay_passes_in_turns_solve_as_passes_in_one_go(recorded):
    import qpbench.measure.replay as replay_module

    trace = load_trace(recorded[0])
    ref = reference(trace)
    whole = replay_module.replay_pass(trace, ref, "osqp", "hot", "default", None, 0)
    a = replay_module.ReplayPass(trace, ref, "osqp", "hot", "default", None, 0)
    b = replay_module.ReplayPass(trace, ref, "piqp", "hot", "default", None, 0)
    turns = []
    for start in range(0, STEPS, 7):
        turns += a.solve(range(start, min(start + 7, STEPS)))
        b.solve(range(start, min(start + 7, STEPS)))
    fields = ReplayRow._fields
    same = [fields.index(f) for f in ("step", "status", "iterations", "objective", "u0_error")]
    assert [[r[i] for i in same] for r in turns] == [[r[i] for i in same] for r in whole]


def test_replay_times_its_solves_with_the_garbage_collector_paused(recorded, gc_during_solves):
    import gc

    import qpbench.measure.replay as replay_module

    trace = load_trace(recorded[0])
    ref = reference(trace)
    seen = gc_during_solves(replay_module)
    replay(trace, ref, "piqp", "hot", "default", repeats=1)
    assert seen == [False] * STEPS
    assert gc.isenabled()


def test_replay_judges_other_solvers_against_the_reference(recorded):
    trace = load_trace(recorded[0])
    ref = reference(trace)
    _, summary = replay(trace, ref, "osqp", "hot", "default", repeats=1)
    assert summary["objective_error"]["median"] < 1e-2
    assert summary["u0_error"]["n"] == STEPS
    bogus = Reference(ref.solver, ref.objective + 1.0, ref.u0)
    _, worse = replay(trace, bogus, "piqp", "cold", "default", repeats=1)
    assert worse["objective_error"]["median"] > 1e-7


def test_a_form_update_is_not_recorded(world):
    """A trace keeps the sparse problem's steps; a form's, which may change P, is refused."""
    f, params = drone(world, "mpc", "paper")
    update = next(lap_steps(world, f, params, count=1))
    own = build_form("condensed", f.qp).update(update)
    assert update.P_values is None and own.P_values is not None
    recorder = TraceRecorder(f.qp)
    recorder.record(update, None)
    with pytest.raises(TraceError, match="this update changes P"):
        recorder.record(own, None)


@pytest.mark.skipif("daqp" not in available(), reason="daqp is not installed")
def test_a_trace_of_time_varying_stages_replays_on_the_condensed_form(world, tmp_path):
    """DAQP replays on the condensed form, built from the trace: condensed anew per step."""
    f, params = drone(world, "mpc", "paper")
    recorder = TraceRecorder(f.qp)
    for update in lap_steps(world, f, params, count=4):
        recorder.record(update, None)
    path = tmp_path / "ltv.npz"
    recorder.save(path, {"id": "mpc/daqp/hot/default/paper"})
    trace = load_trace(path)
    assert isinstance(replay_form(frozenset({"condensed"}), trace.qp()), VaryingCondensedForm)
    _, summary = replay(trace, reference(trace), "daqp", "hot", "default", repeats=1)
    assert summary["success_rate"] == 1.0 and summary["objective_error"]["max"] < 1e-6


def test_performance_profile():
    times = {"a": np.array([1.0, 2.0, np.inf]), "b": np.array([2.0, 1.0, 4.0])}
    prof = performance_profile(times, np.array([1.0, 2.0, 10.0]))
    assert prof["a"] == pytest.approx([1 / 3, 2 / 3, 2 / 3])
    assert prof["b"] == pytest.approx([2 / 3, 1.0, 1.0])


def test_export_round_trip(recorded, tmp_path):
    trace = load_trace(recorded[0])
    out = tmp_path / "qp7.npz"
    export_qp(trace, 7, out)
    problem = load_qp(out)
    qp = trace.qp()
    qp.apply(trace.update(7))
    z = make_backend("piqp", qp, mode="cold", profile="high").solve(trace.update(7), None).x
    solution = qpsolvers.solve_problem(problem, "piqp", eps_abs=1e-9, eps_rel=0.0)
    assert solution.found
    assert float(0.5 * solution.x @ (problem.P @ solution.x) + problem.q @ solution.x) == \
        pytest.approx(ResidualChecker(qp)(z, None).objective, rel=1e-9)
    with np.load(out, allow_pickle=False) as data:  # sparse, no pickle
        assert data["P_data"].size == problem.P.nnz < problem.P.shape[0] ** 2 / 10
    with pytest.raises(TraceError, match="outside the trace"):
        export_qp(trace, STEPS, out)


@pytest.mark.parametrize(("damage", "message"), [
    ("truncate", "not a readable trace"),
    ("version", "format version 99"),
    ("steps", "truncated"),
    ("other", "not a qpbench trace"),
])
def test_bad_traces_are_rejected(recorded, tmp_path, damage, message):
    path = tmp_path / "bad.npz"
    if damage == "truncate":
        path.write_bytes(recorded[0].read_bytes()[:1000])
    else:
        with np.load(recorded[0], allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays["meta"]))
        meta.update({"version": 99} if damage == "version" else
                    {"steps": STEPS + 1} if damage == "steps" else {"format": "other"})
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez(path, **arrays)
    with pytest.raises(TraceError, match=message):
        load_trace(path)
    assert main(["replay", str(path)]) == 2
    assert zipfile.is_zipfile(recorded[0])


@pytest.mark.slow
def test_cli_records_and_replays(tmp_path, capsys):
    trace = tmp_path / "mpc.npz"
    args = ["--solvers", "piqp", "--controllers", "lmpc", "--laps", "1", "--constraints",
            "paper", "--record", str(trace), "--out", str(tmp_path / "run"), "-q"]
    assert main(args) == 0
    assert len(load_trace(trace)) > 1000
    assert main(["replay", str(trace), "--solvers", "piqp", "--modes", "cold,warm",
                 "--repeats", "1", "--out", str(tmp_path / "rep")]) == 0
    doc = json.loads((tmp_path / "rep" / "replay.json").read_text())
    entries = {e["id"]: e for e in doc["entries"]}
    assert entries["piqp/warm/default"]["status"] == "unsupported"
    assert entries["piqp/cold/default"]["success_rate"] == 1.0
    assert doc["performance_profile"]["share"]["piqp/cold/default"][0] == 1.0
    assert main(["--solvers", "piqp,osqp", "--controllers", "mpc", "--record", str(trace),
                 "--out", str(tmp_path / "x")]) == 2
    assert "--record needs exactly one" in capsys.readouterr().err


@pytest.mark.slow
def test_runs_repeat_exactly(tmp_path):
    """Iterations, objectives, statuses and lap times are identical between two runs."""
    outputs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert main(["--solvers", "piqp,osqp", "--controllers", "lmpc", "--laps", "1",
                     "--constraints", "paper", "--out", str(out), "-q"]) == 0
        # csv, not split(","): a failure reason names its row as "block, step k"
        lines = list(csv.reader(io.StringIO((out / "solves.csv").read_text())))
        header = lines[0]
        keep = [header.index(c) for c in ("case", "lap", "step", "status", "ok", "iterations",
                                          "objective", "primal_residual", "dual_residual",
                                          "reason", "applied")]
        rows = [[line[i] for i in keep] for line in lines[1:]]
        doc = json.loads((out / "results.json").read_text())
        laps = [(c["id"], [lap["lap_time_s"] for lap in c["laps"]]) for c in doc["cases"]]
        outputs.append((rows, laps))
    assert outputs[0] == outputs[1]
    assert len(outputs[0][0]) > 2000
