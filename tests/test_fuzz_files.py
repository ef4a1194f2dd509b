"""A fuzzer of every file qpbench reads: damaged input is one line and exit code 2.

Valid files (the small run in ``tests/data/small-run``, a trace of a few MPC steps, the
bundled ``loop`` track and a sweep file) are mutated by :mod:`mutations` and fed to every
subcommand that reads them, in process. Whatever the mutation, the command exits with 2
and exactly one line ``qpbench: error: ...`` on stderr, or succeeds when the mutation
happened to keep the file valid (``compare`` may also find a regression, exit 1); no
exception escapes, and a failing command emits no warning (the command line would print it
as more lines). ``sweep``, ``run --track`` and ``run --resume`` stop where they would
start flying.

Examples per test: 25, the same ones every run, with each figure plotted but neither laid
out nor rendered (that takes a second a report; the readers and the plotting calls are
what the fuzzer is for). ``QPBENCH_FUZZ_EXAMPLES=2000`` runs a longer soak with fresh
random examples each time, and renders every figure.
"""

import gzip
import importlib.util
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mutations import (
    dump_json,
    dump_toml,
    mutate_bytes,
    mutate_csv,
    mutate_doc,
    mutate_npz,
)
from support import LOOP, record_small_trace, stderr_extras

from qpbench.cli import optimal as cli_optimal
from qpbench.cli import runner
from qpbench.cli.main import main
from qpbench.measure.trace_check import META as TRACE_META
from qpbench.report import figures
from qpbench.report.inputs import ENTRY_OK, REPLAY
from qpbench.report.tradeoff import TRADEOFF
from qpbench.results.schema import RESULTS, Obj
from qpbench.run import grid_run, sweep, sweep_file

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DATA = Path(__file__).parent / "data" / "small-run"
casadi_found = importlib.util.find_spec("casadi") is not None
SOAK = "QPBENCH_FUZZ_EXAMPLES" in os.environ
FUZZ = settings(max_examples=int(os.environ.get("QPBENCH_FUZZ_EXAMPLES", "25")),
                deadline=None, database=None, derandomize=not SOAK, print_blob=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow, HealthCheck.data_too_large])
SWEEP = b"""[sweep]
controllers = ["mpc", "lmpc"]
[grid]
solvers = ["osqp"]
modes = ["hot"]
profiles = ["default"]
constraints = ["safe"]
horizon = [10, 20]
safe_set_points = [60]
tracks = ["loop"]
laps = [2]
"""


class Planned(Exception):
    """Raised where a command would start flying cases: it got that far without an error."""


@pytest.fixture(scope="module")
def trace_bytes(tmp_path_factory):
    """A trace of three MPC steps on the loop track (N = 5), as bytes."""
    return record_small_trace(tmp_path_factory.mktemp("trace") / "mpc.npz").read_bytes()


@pytest.fixture(autouse=True)
def quick_figures(monkeypatch):
    """Outside a soak, figures are plotted and not rendered (the report's own tests do)."""
    if not SOAK:
        monkeypatch.setattr(figures, "_save", lambda fig, path: path)


def planned(*args, **kwargs):
    raise Planned


@pytest.fixture
def no_flying(monkeypatch):
    """``run`` and ``sweep`` stop with :class:`Planned` where they would fly cases."""
    monkeypatch.setattr(runner, "World", planned)
    monkeypatch.setattr(sweep, "execute", planned)


@pytest.fixture
def resume_stops(monkeypatch):
    """``run --resume`` reads the run's files, then stops where it would fly the rest."""
    monkeypatch.setattr(runner, "World", lambda *args, **kwargs: None)
    monkeypatch.setattr(runner, "_fly", planned)
    monkeypatch.setattr(sweep, "execute", planned)  # a stored command may name a sweep
    monkeypatch.setattr(cli_optimal, "optimal_lap", planned)  # optimal --from reads, then


def run(capsys, argv, allowed=(0, 2)):
    """Run ``qpbench ARGV``; check the exit code, and one error line when it is 2."""
    capsys.readouterr()
    with stderr_extras() as extras:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
        except Planned:
            code = 0
    err = capsys.readouterr().err.splitlines()
    assert code in allowed, (code, err)
    if code == 2:
        assert len(err) == 1 and err[0].startswith("qpbench: error: "), err
        assert "Traceback" not in err[0] and not extras, (err, extras)
    return code


def run_dir(replaced):
    """A copy of the small run with the files in ``replaced`` (name: bytes) swapped in."""
    out = Path(tempfile.mkdtemp(prefix="qpbench-fuzz-"))
    shutil.copytree(DATA, out / "run")
    for name, raw in replaced.items():
        if raw is None:
            (out / "run" / name).unlink()
        else:
            (out / "run" / name).write_bytes(raw)
    return out


def check_report(capsys, name, raw, compare=False, also=None):
    """``report``, ``--resume`` (and ``compare`` three ways) on the small run with ``name``
    replaced (and the files of ``also``: None removes one)."""
    out = run_dir({name: raw, **(also or {})})
    try:
        run(capsys, ["report", str(out / "run")])
        run(capsys, ["--resume", str(out / "run")])
        if name in ("results.json", "laps.npz") and casadi_found:  # its start lap's files
            run(capsys, ["optimal", "--from", str(out / "run"), "--out", str(out / "o.npz")])
        if compare:
            run(capsys, ["compare", str(out / "run"), str(DATA), "--no-timing"], (0, 1, 2))
            run(capsys, ["compare", str(DATA), str(out / "run" / name)], (0, 1, 2))
            run(capsys, ["compare", str(DATA), str(out / "run"), "--format", "github"])
    finally:
        shutil.rmtree(out)


def spec_keys(*specs):
    """Every key an object spec (or one inside it) names: the keys readers read."""
    keys, todo = set(), list(specs)
    while todo:
        spec = todo.pop()
        if isinstance(spec, Obj):
            keys |= set(spec.required) | set(spec.optional)
            todo += [*spec.required.values(), *spec.optional.values()]
        todo += [getattr(spec, name) for name in ("item", "value") if hasattr(spec, name)]
        todo += list(getattr(spec, "items", ()))
    return keys


RESULTS_KEYS = spec_keys(RESULTS)
REPLAY_KEYS = spec_keys(REPLAY, ENTRY_OK)
TRACE_KEYS = spec_keys(TRACE_META) | {"format", "version"}
TRACK_KEYS = {"name", "width", "height", "segments", "length", "radius", "angle", "vertical"}
SWEEP_KEYS = {*sweep_file.GRID_KEYS, "sweep", "grid", "controllers"}


def json_bytes(data, raw, focus):
    """A JSON file's bytes, mutated as a document or as bytes."""
    if data.draw(st.booleans()):
        return dump_json(mutate_doc(data, json.loads(raw), focus=focus))
    return mutate_bytes(data, raw)


@FUZZ
@given(data=st.data())
def test_results_json(capsys, resume_stops, data):
    raw = (DATA / "results.json").read_bytes()
    check_report(capsys, "results.json", json_bytes(data, raw, RESULTS_KEYS), compare=True)


@FUZZ
@given(data=st.data())
def test_replay_json(capsys, resume_stops, data):
    raw = (DATA / "replay.json").read_bytes()
    check_report(capsys, "replay.json", json_bytes(data, raw, REPLAY_KEYS))


@FUZZ
@given(data=st.data())
def test_solves_csv(capsys, resume_stops, data):
    raw = (DATA / "solves.csv").read_bytes()
    mutated = mutate_csv(data, raw) if data.draw(st.booleans()) else mutate_bytes(data, raw)
    check_report(capsys, "solves.csv", mutated)


@FUZZ
@given(data=st.data())
def test_solves_csv_gz(capsys, resume_stops, data):
    """The gzipped table a committed example keeps: its stream or its text damaged."""
    raw = (DATA / "solves.csv").read_bytes()
    if data.draw(st.booleans()):
        mutated = gzip.compress(mutate_csv(data, raw))
    else:
        mutated = mutate_bytes(data, gzip.compress(raw))
    check_report(capsys, "solves.csv.gz", mutated, also={"solves.csv": None})


@FUZZ
@given(data=st.data())
def test_laps_npz(capsys, resume_stops, data):
    check_report(capsys, "laps.npz", mutate_npz(data, (DATA / "laps.npz").read_bytes()))


@FUZZ
@given(data=st.data())
def test_trace(capsys, trace_bytes, data):
    with tempfile.TemporaryDirectory(prefix="qpbench-fuzz-") as tmp:
        path = Path(tmp) / "trace.npz"
        path.write_bytes(mutate_npz(data, trace_bytes, meta_key="meta", focus=TRACE_KEYS))
        step = data.draw(st.sampled_from(["0", "2", "-1", "3"]))
        run(capsys, ["export", str(path), "--step", step, "--out", str(Path(tmp) / "qp.npz")])
        run(capsys, ["replay", str(path), "--solvers", "osqp", "--modes", "cold",
                     "--repeats", "1", "--out", str(Path(tmp) / "replay")])


def toml_bytes(data, raw, focus):
    """A TOML file's bytes, mutated as a document or as bytes."""
    if data.draw(st.booleans()):
        doc = tomllib.loads(raw.decode())
        return dump_toml(mutate_doc(data, doc, nulls=False, focus=focus))
    return mutate_bytes(data, raw)


@FUZZ
@given(data=st.data())
def test_track_file(capsys, no_flying, data):
    raw = LOOP.encode()
    with tempfile.TemporaryDirectory(prefix="qpbench-fuzz-") as tmp:
        path = Path(tmp) / "track.toml"
        path.write_bytes(toml_bytes(data, raw, TRACK_KEYS))
        run(capsys, ["track", str(path), "--out", str(Path(tmp) / "track.png")])
        run(capsys, ["run", "--track", str(path), "--controllers", "lqr",
                     "--out", str(Path(tmp) / "run")])


@FUZZ
@given(data=st.data())
def test_sweep_file(capsys, no_flying, data):
    with tempfile.TemporaryDirectory(prefix="qpbench-fuzz-") as tmp:
        path = Path(tmp) / "sweep.toml"
        path.write_bytes(toml_bytes(data, SWEEP, SWEEP_KEYS))
        run(capsys, ["sweep", str(path), "--out", str(Path(tmp) / "out")])


@pytest.fixture(scope="module")
def tradeoff_parts(tmp_path_factory):
    """Two hand-made tradeoff directories of one world (test_tradeoff_merge's), as bytes."""
    from test_tradeoff_merge import part, spec_of

    base = tmp_path_factory.mktemp("tradeoff")
    dirs = [part(base / "a", spec_of()), part(base / "b", spec_of(budgets=(10,)))]
    return {d.name: {f.name: f.read_bytes() for f in d.iterdir()} for d in dirs}


TRADEOFF_KEYS = RESULTS_KEYS | spec_keys(TRADEOFF) | {
    "solvers", "tolerances", "budgets", "constraints", "forms", "reference", "quick",
    "settings", "rungs", "axis", "value", "form", "params"}


@FUZZ
@given(data=st.data())
def test_tradeoff_files(capsys, monkeypatch, tradeoff_parts, data):
    """A tradeoff's files damaged: its report, its resume and a merge with a sound part."""
    pytest.importorskip("piqp")
    monkeypatch.setattr(grid_run, "execute", planned)
    name = data.draw(st.sampled_from(["results.json", "solves.csv", "laps.npz"]))
    raw = tradeoff_parts["b"][name]
    if name == "results.json":
        mutated = json_bytes(data, raw, TRADEOFF_KEYS)
    elif name == "solves.csv":
        mutated = mutate_csv(data, raw) if data.draw(st.booleans()) else mutate_bytes(data, raw)
    else:
        mutated = mutate_npz(data, raw)
    with tempfile.TemporaryDirectory(prefix="qpbench-fuzz-") as tmp:
        for part, files in tradeoff_parts.items():
            (Path(tmp) / part).mkdir()
            for file, content in files.items():
                (Path(tmp) / part / file).write_bytes(content)
        (Path(tmp) / "b" / name).write_bytes(mutated)
        a, b = str(Path(tmp) / "a"), str(Path(tmp) / "b")
        run(capsys, ["merge", a, b, "--out", str(Path(tmp) / "m")])
        run(capsys, ["merge", a, b, "--out", str(Path(tmp) / "m2"), "--across-machines"])
        run(capsys, ["report", b])
        run(capsys, ["tradeoff", "--resume", b])
