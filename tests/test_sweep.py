"""Sweeps: the grid file, a local pool, and a Dask LocalCluster with two workers."""

import csv
import importlib.util

import numpy as np
import pytest

from qpbench.cli.main import main
from qpbench.errors import QPBenchError
from qpbench.results.files import load_results
from qpbench.run import sweep
from qpbench.run.sweep_file import load_sweep
from qpbench.solvers import register, unregister

GRID = """
[sweep]
controllers = ["mpc"]
[grid]
solvers = ["piqp", "osqp"]
horizon = [10, 20]
tracks = ["loop"]
"""


needs_distributed = pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                                       reason="dask's distributed is not installed")


def sweep_file(tmp_path, text=GRID):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


def test_the_grid_is_every_combination(tmp_path):
    points = load_sweep(sweep_file(tmp_path))
    assert [(p.case.solver, p.horizon) for p in points] == [
        ("piqp", 10), ("osqp", 10), ("piqp", 20), ("osqp", 20)]
    assert {p.case.mode for p in points} == {"hot"} and {p.laps for p in points} == {1}
    assert points[0].id == "mpc/piqp/hot/default/safe/N=10/K=60/laps=1/loop"


def test_forms_and_safe_set_laps_are_axes_of_the_grid(tmp_path):
    text = ("[sweep]\ncontrollers = ['mpc', 'lmpc']\n[grid]\nsolvers = ['daqp', 'piqp']\n"
            "forms = ['sparse', 'condensed']\nsafe_set_laps = [1, 2]\ntracks = ['loop']\n")
    ids = [p.case.id for p in load_sweep(sweep_file(tmp_path, text))]
    mpc = [f"mpc/{s}/hot/default/safe{f}" for s in ("daqp", "piqp") for f in ("", "/condensed")]
    lmpc = [f"lmpc/{s}/hot/default/safe{f}{L}" for s in ("daqp", "piqp")
            for f in ("", "/condensed") for L in ("", "/L2")]
    assert ids == mpc + lmpc  # MPC has no safe set: one point per form, not per laps


def test_mpc_lead_is_an_axis_of_mpc_points_only(tmp_path):
    text = ("[sweep]\ncontrollers = ['mpc', 'lmpc']\n[grid]\nsolvers = ['piqp']\n"
            "mpc_lead = [20, 30.0]\ntracks = ['loop']\n")
    points = load_sweep(sweep_file(tmp_path, text))
    assert [p.id for p in points] == [
        "mpc/piqp/hot/default/safe/N=30/K=60/laps=1/lead=20/loop",
        "mpc/piqp/hot/default/safe/N=30/K=60/laps=1/lead=30/loop",
        "lmpc/piqp/hot/default/safe/N=30/K=60/laps=30/loop"]  # LMPC has no target
    assert [p.params.get("mpc_lead_m") for p in points] == [20.0, 30.0, None]
    plain = load_sweep(sweep_file(tmp_path, "[grid]\nsolvers = ['piqp']\n"))[0]
    assert "mpc_lead_m" not in plain.params and "lead=" not in plain.id  # ids as before


def test_a_swept_mpc_lead_is_the_one_flown(tmp_path):
    """U-turns of radius 7.6 m: MPC stalls at its default 30 m lead and flies at 20 m."""
    track = tmp_path / "tight.toml"
    track.write_text('name = "tight"\nwidth = 15.0\nheight = 15.0\n'
                     "[[segments]]\nlength = 30.0\n[[segments]]\nradius = 7.6\nangle = 180.0\n"
                     "[[segments]]\nlength = 30.0\n[[segments]]\nradius = 7.6\nangle = 180.0\n")
    text = f"[grid]\nsolvers = ['piqp']\nmpc_lead = [20, 30]\ntracks = ['{track}']\n"
    flown = [sweep.run_point(p, {}).entry for p in load_sweep(sweep_file(tmp_path, text))]
    assert [(e["status"], e["params"]["mpc_lead_m"]) for e in flown] == [
        ("ok", 20.0), ("failed", 30.0)]
    assert "leads the drone by 30 m" in flown[1]["error"]


def test_a_swept_form_is_flown_on_that_form():
    """DAQP takes the condensed form only: a sweep without the axis could not fly it."""
    pytest.importorskip("daqp")
    points = {p.case.form: p for p in load_sweep_text(
        "[grid]\nsolvers = ['daqp']\nforms = ['sparse', 'condensed']\nhorizon = [10]\n"
        "tracks = ['loop']\n")}
    flown = {form: sweep.run_point(point, {}).entry for form, point in points.items()}
    assert flown["sparse"]["status"] == "unsupported"
    assert "takes condensed" in flown["sparse"]["error"]
    condensed = flown["condensed"]
    assert condensed["status"] == "ok" and condensed["form"] == "condensed"
    assert condensed["id"] == "mpc/daqp/hot/default/safe/condensed/N=10/K=60/laps=1/loop"
    assert condensed["solves"]["form_ms"]["median"] > 0  # the condensing, timed apart


def test_the_sweep_figures_keep_forms_and_safe_set_laps_apart():
    from qpbench.report.sweep_section import _case_name
    case = {"controller": "lmpc", "solver": "piqp", "mode": "hot", "profile": "default",
            "constraints": "safe", "form": "condensed", "safe_set_laps": 4}
    assert _case_name(case) == "lmpc/piqp/hot/default/safe/condensed/L4"
    assert _case_name({**case, "form": "sparse", "safe_set_laps": 1}) == \
        "lmpc/piqp/hot/default/safe"


def load_sweep_text(text):
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as tmp:
        return load_sweep(sweep_file(Path(tmp), text))


@pytest.mark.parametrize(("text", "message"), [
    ("[grid]\nsolvers = ['piqp']\nhorizon = [0]\n", "at least 1"),
    ("[grid]\nsolvers = ['piqp']\nforms = ['dense']\n", "unknown form 'dense'"),
    ("[grid]\nsolvers = ['piqp']\nmpc_lead = [0.5]\n", "at least 1 and at most 10000"),
    ("[grid]\nsolvers = ['piqp']\nmpc_lead = [nan]\n", "at least 1 and at most 10000"),
    ("[grid]\nsolvers = ['piqp']\nmpc_lead = ['far']\n", "non-empty list of floats"),
    ("[grid]\nsolvers = ['piqp']\nmpc_lead = [5000]\ntracks = ['loop']\n",
     "mpc_lead 5000 m is longer than track 'loop'"),
    ("[grid]\nsolvers = ['piqp']\ntracks = ['thin.toml']\n", "leaves no tube"),
    ("[grid]\nsolvers = ['piqp']\nsafe_set_laps = [0]\n", "at least 1"),
    ("[grid]\nsolvers = ['piqp']\nsafe_set_laps = [64]\nsafe_set_points = [200]\n",
     "makes more than 10000 safe-set points"),
    ("[grid]\nsolvers = ['piqp']\nhorizon = ['ten']\n", "list of ints"),
    ("[grid]\nsolvers = ['nope']\n", "unknown solver 'nope'"),
    ("[grid]\nsolvers = ['piqp']\nmodes = ['lukewarm']\n", "unknown mode 'lukewarm'"),
    ("[grid]\nsolvers = ['piqp']\ncolour = [1]\n", "unknown grid key(s) ['colour']"),
    ("[grid]\nhorizon = [10]\n", "needs 'solvers'"),
    ("[grid]\nsolvers = ['piqp']\ntracks = ['no/such.toml']\n", "no such file"),
    ("[sweep]\ncontrollers = ['pid']\n[grid]\nsolvers = ['piqp']\n", "controllers"),
    ("solvers = 1\n", "needs a [grid] table"),
    ("[grid\n", "not valid TOML"),
])
def test_bad_sweep_files(tmp_path, capsys, monkeypatch, text, message):
    monkeypatch.chdir(tmp_path)  # where thin.toml is: a track narrower than the safe tube's
    (tmp_path / "thin.toml").write_text(  # two margins
        'width = 0.9\nheight = 10.0\n[[segments]]\nradius = 10.0\nangle = 360.0\n')
    path = sweep_file(tmp_path, text)
    with pytest.raises(QPBenchError) as err:
        load_sweep(path)
    assert message in str(err.value)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    assert message in capsys.readouterr().err


def check(out):
    doc = load_results(out)
    cases = {c["id"]: c for c in doc["cases"]}
    assert len(cases) == 4 and all(c["status"] == "ok" for c in cases.values())
    assert {c["params"]["horizon"] for c in cases.values()} == {10, 20}
    assert doc["meta"]["sweep"]["parallel_load"] is True
    text = (out / "report.md").read_text()
    assert "## Sweep" in text and "Measured under parallel load" in text
    assert (out / "figures" / "sweep_horizon.png").exists()
    rows = (out / "solves.csv").read_text().splitlines()[1:]
    assert {r.split(",")[0] for r in rows} == set(cases)
    return cases


@pytest.mark.slow
def test_a_sweep_on_a_local_pool(tmp_path):
    assert main(["sweep", str(sweep_file(tmp_path)), "--jobs", "2", "--out",
                 str(tmp_path / "out")]) == 0
    check(tmp_path / "out")


@pytest.mark.slow
@needs_distributed
def test_a_sweep_on_a_dask_local_cluster(tmp_path):
    import distributed

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert main(["sweep", str(sweep_file(tmp_path)), "--scheduler",
                     cluster.scheduler_address, "--out", str(tmp_path / "out")]) == 0
    cases = check(tmp_path / "out")
    local = tmp_path / "local"
    assert main(["sweep", str(sweep_file(tmp_path)), "--jobs", "1", "--out", str(local)]) == 0
    for name, case in {c["id"]: c for c in load_results(local)["cases"]}.items():
        assert [lap["lap_time_s"] for lap in case["laps"]] == \
            [lap["lap_time_s"] for lap in cases[name]["laps"]]  # same figures either way


@pytest.mark.slow
@needs_distributed
def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    assert main(["sweep", str(sweep_file(tmp_path)), "--scheduler", "tcp://127.0.0.1:9",
                 "--out", str(tmp_path / "out")]) == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err


@pytest.mark.slow
def test_a_crashing_point_takes_only_itself_down_on_the_local_pool(tmp_path, guard_marked):
    from test_isolation import _kill_the_worker, faulty

    register(faulty("t-kill", _kill_the_worker))  # it kills its worker, guarded or not
    try:
        run_crashing_sweep(tmp_path)
    finally:
        unregister("t-kill")


def run_crashing_sweep(tmp_path):
    grid = GRID.replace('solvers = ["piqp", "osqp"]', 'solvers = ["t-kill", "piqp"]')
    assert main(["sweep", str(sweep_file(tmp_path, grid)), "--jobs", "2", "--out",
                 str(tmp_path / "out")]) == 0
    cases = {c["id"]: c for c in load_results(tmp_path / "out")["cases"]}
    statuses = {(c["solver"], c["params"]["horizon"]): c["status"] for c in cases.values()}
    assert statuses == {("t-kill", 10): "crashed", ("t-kill", 20): "crashed",
                        ("piqp", 10): "ok", ("piqp", 20): "ok"}


@pytest.mark.slow
def test_a_hung_point_is_flown_again_guarded_on_the_local_pool(tmp_path):
    from test_isolation import _hang, faulty

    register(faulty("t-hang-late", _hang, after=250))  # solve 250 of each process hangs
    try:
        grid = GRID.replace('solvers = ["piqp", "osqp"]', 'solvers = ["t-hang-late", "piqp"]')
        # 5 s: no honest solve of these QPs comes near it, even on a loaded machine (2 s
        # let a second, slow but sound solve count as hung under a load of 8)
        assert main(["sweep", str(sweep_file(tmp_path, grid)), "--jobs", "2",
                     "--solve-timeout", "5", "--out", str(tmp_path / "out")]) == 0
    finally:
        unregister("t-hang-late")
    cases = {(c["solver"], c["params"]["horizon"]): c
             for c in load_results(tmp_path / "out")["cases"]}
    for horizon in (10, 20):
        hung, piqp = cases["t-hang-late", horizon], cases["piqp", horizon]
        assert hung["status"] == "ok" and hung["guarded"].startswith(
            "a step gave no answer within 5 s")
        assert hung["solves"]["failed"] == 1  # the one solve the guard stopped
        assert hung["laps"][0]["lap_time_s"] == piqp["laps"][0]["lap_time_s"]
        assert piqp["guarded"] is None


ONE_POINT = """
[grid]
solvers = ["piqp"]
horizon = [10]
tracks = ["loop"]
"""


@pytest.fixture
def in_process_cluster():
    """A Dask cluster whose worker is a thread of this process (no processes to start)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def deterministic(out):
    """A run's figures that do not depend on the machine: laps, solve rows, traces."""
    cases = {c["id"]: c["laps"] for c in load_results(out)["cases"]}
    with (out / "solves.csv").open(newline="") as f:
        rows = [{k: v for k, v in r.items() if not k.endswith("_ns") and k != "solver_time_s"}
                for r in csv.DictReader(f)]
    with np.load(out / "laps.npz", allow_pickle=False) as data:
        traces = {key: data[key] for key in data.files}
    return cases, rows, traces


def test_a_good_payload_round_trips_through_a_dask_cluster(tmp_path, in_process_cluster):
    path = sweep_file(tmp_path, ONE_POINT)
    assert main(["sweep", str(path), "--scheduler", in_process_cluster, "--out",
                 str(tmp_path / "dask")]) == 0
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    (dask_laps, dask_rows, dask_traces), (laps, rows, traces) = (
        deterministic(tmp_path / "dask"), deterministic(tmp_path / "local"))
    assert dask_laps == laps and len(laps) == 1
    assert dask_rows == rows and len(rows) > 100
    assert set(dask_traces) == set(traces)
    for key, values in traces.items():
        np.testing.assert_array_equal(dask_traces[key], values)


def hostile_point(point, settings, on_failure):
    """A Dask worker that returns an object, not JSON bytes."""
    from test_wire import Hostile

    return Hostile()


def malformed_point(point, settings, on_failure):
    """A Dask worker that returns JSON bytes of another shape."""
    return b'{"format": "qpbench-point", "version": 1, "entry": {}, "rows": [], "traces": {}}'


@pytest.mark.parametrize(("worker", "why"), [
    (hostile_point, "not bytes of JSON text"),
    (malformed_point, "entry 'id' is not the point's"),
])
def test_what_a_dask_worker_returns_is_refused_in_one_line_unless_it_is_a_result(
        tmp_path, capsys, monkeypatch, in_process_cluster, worker, why):
    from test_wire import Hostile

    monkeypatch.setattr(sweep, "remote_point", worker)
    assert main(["sweep", str(sweep_file(tmp_path, ONE_POINT)), "--scheduler",
                 in_process_cluster, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        "qpbench: error: refused what the Dask cluster returned for point mpc/piqp/")
    assert why in err[0]
    assert "reduce" not in Hostile.touched and "repr" not in Hostile.touched


def test_a_sweep_claims_its_out_as_a_run_does(tmp_path, capsys):
    from qpbench.results.outdir import claim

    grid = sweep_file(tmp_path)
    out = tmp_path / "held"
    with claim(out):  # another qpbench command holds it
        assert main(["sweep", str(grid), "--out", str(out), "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "in use by another qpbench command" in err[0]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("the user's")
    assert main(["sweep", str(grid), "--out", str(mine), "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not empty (notes.txt)" in err[0]
    assert (mine / "notes.txt").read_text() == "the user's"
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
