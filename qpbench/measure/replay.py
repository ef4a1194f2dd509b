"""Open-loop replay: the identical QP sequence of a trace, solved by each backend.

Every backend gets the same QPs and the same hints (those the recording solver's shifted
solutions gave), so timings compare like with like. Each QP also gets a reference
solution from a high-accuracy solve (PIQP, then Clarabel, at the ``high`` profile), and
each answer is judged by the harness's residuals, its objective error
``|f - f_ref| / max(1, |f_ref|)`` and its first-input error ``|u0 - u0_ref|_inf``, what the
plant would receive. With the paper's LMPC costs (Q = R = 0) the minimiser is not
unique: two exact solvers may return different inputs with equal objectives, so the
first-input error bounds how different the applied inputs are, not how wrong they are.

A sequence is replayed ``repeats`` times, interleaved: every combination of solver, mode
and profile makes its first pass before any makes its second, and within a repeat they
take turns every :data:`CHUNK` QPs (each keeping its own backend), so that a slow spell of
a shared machine falls on all of them rather than on one. Each pass starts from a fresh
backend, with Python's cyclic garbage collector paused. The first solve of each pass (a
setup in ``hot`` mode) is kept apart from the time statistics; when the medians of the
repeats differ by more than 5 %, the result carries a warning. ``best_call_ms`` takes
each QP's fastest call over the repeats, the figure least moved by the machine.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from qpbench.control.receding import failure_reason
from qpbench.errors import QPBenchError, ResultsError, SolverNotAvailable, Unsupported
from qpbench.measure.residuals import ResidualChecker
from qpbench.measure.stats import GEOMEAN_SHIFT_MS, collector_paused, summary
from qpbench.measure.trace import Trace, load_trace
from qpbench.results.files import atomic_write, json_default, metadata
from qpbench.solvers import SolveResult, Status, backend_class, make_backend

REPLAY_FORMAT, REPLAY_VERSION = "qpbench-replay", 1
REFERENCE_SOLVERS = ("piqp", "clarabel")
CHUNK = 50
"""QPs one combination solves before the next takes its turn, within a repeat."""
WRITE_EVERY_S = 60.0
"""How often a long replay rewrites its files with what it has so far."""
REPEAT_SPREAD = 0.05
"""Largest relative spread of the repeats' medians before the result warns."""
ROW_FIELDS = ("step", "repeat", "status", "ok", "iterations", "setup_ns", "update_ns",
              "solve_ns", "call_ns", "objective", "objective_error", "u0_error",
              "primal_residual_rel", "dual_residual_rel", "duality_gap_rel")


@dataclass(frozen=True)
class Reference:
    """High-accuracy solutions of every QP of a trace."""

    solver: str
    objective: np.ndarray
    u0: np.ndarray


def reference(trace: Trace) -> Reference:
    """Solve every QP of ``trace`` at the ``high`` profile with the first available solver."""
    for name in REFERENCE_SOLVERS:
        try:
            backend = make_backend(name, trace.qp(), mode="cold", profile="high")
        except SolverNotAvailable:
            continue
        qp, checker = backend.qp, ResidualChecker(backend.qp)
        objective, u0 = np.full(len(trace), np.nan), np.full((len(trace), _nu(trace)), np.nan)
        for k in range(len(trace)):
            update = trace.update(k)
            qp.apply(update)
            result = backend.solve(update, None)
            if result.status is Status.SOLVED and result.x is not None:
                objective[k] = checker(result.x, result.y).objective
                u0[k] = _u0(trace, result.x)
        return Reference(name, objective, u0)
    raise QPBenchError(f"no reference solver installed (one of {', '.join(REFERENCE_SOLVERS)})")


def _nu(trace: Trace) -> int:
    return int(next(b[3] for b in trace.meta["layout"]["variables"] if b[0] == "u"))


def _u0(trace: Trace, z: np.ndarray) -> np.ndarray:
    start, width = next((b[1], b[3]) for b in trace.meta["layout"]["variables"] if b[0] == "u")
    return z[start : start + width]


def replay(
    trace: Trace, ref: Reference, solver: str, mode: str, profile: str,
    settings: dict[str, Any] | None = None, repeats: int = 2,
) -> tuple[list[tuple], dict[str, Any]]:
    """Replay ``trace`` with one backend ``repeats`` times; return its rows and summary."""
    rows: list[tuple] = []
    for repeat in range(repeats):
        rows.extend(replay_pass(trace, ref, solver, mode, profile, settings, repeat))
    return rows, _summary(rows, repeats)


class ReplayPass:
    """One pass of one combination over a trace, from a fresh backend, solved in chunks."""

    def __init__(
        self, trace: Trace, ref: Reference, solver: str, mode: str, profile: str,
        settings: dict[str, Any] | None, repeat: int,
    ) -> None:
        self.trace, self.ref, self.repeat = trace, ref, repeat
        self.backend = make_backend(solver, trace.qp(), mode=mode, profile=profile,
                                    settings=settings)
        self.checker, self.tol = ResidualChecker(self.backend.qp), self.backend.accept_tolerance

    def solve(self, steps: range) -> list[tuple]:
        """Solve the QPs ``steps`` (the next ones of the pass); rows of :data:`ROW_FIELDS`."""
        trace, backend, rows = self.trace, self.backend, []
        for k in steps:
            update = trace.update(k)
            backend.qp.apply(update)
            t0 = time.perf_counter_ns()
            try:
                result = backend.solve(update, trace.hint(k))
            except Exception as exc:  # a crash is one failed solve
                result = SolveResult(Status.ERROR, None, None, 0, message=str(exc))
            call_ns = time.perf_counter_ns() - t0
            rows.append(_row(trace, self.ref, self.checker, self.tol, k, self.repeat, result,
                             call_ns))
        return rows


def replay_pass(
    trace: Trace, ref: Reference, solver: str, mode: str, profile: str,
    settings: dict[str, Any] | None, repeat: int,
) -> list[tuple]:
    """Solve every QP of ``trace`` once with a fresh backend; rows of :data:`ROW_FIELDS`."""
    with collector_paused():
        return ReplayPass(trace, ref, solver, mode, profile, settings, repeat).solve(
            range(len(trace)))


def _row(trace: Trace, ref: Reference, checker: ResidualChecker, tol: float, k: int,
         repeat: int, r: SolveResult, call_ns: int) -> tuple:
    nan = float("nan")
    if r.x is None:
        accuracy = (nan,) * 6
        ok = False
    else:
        res = checker(r.x, r.y)
        ok = not failure_reason(r, res, tol)
        f_ref = ref.objective[k]
        accuracy = (res.objective, abs(res.objective - f_ref) / max(1.0, abs(f_ref)),
                    float(np.max(np.abs(_u0(trace, r.x) - ref.u0[k]))),
                    res.primal_rel, res.dual_rel, res.gap_rel)
    return (k, repeat, r.status.value, ok, r.iterations, r.setup_ns, r.update_ns, r.solve_ns,
            call_ns, *accuracy)


def _summary(rows: list[tuple], repeats: int) -> dict[str, Any]:
    col = {name: i for i, name in enumerate(ROW_FIELDS)}
    data = {name: np.array([r[i] for r in rows], dtype=float) for name, i in col.items()
            if name != "status"}
    later = data["step"] > 0  # the first solve of each repeat is kept apart
    medians = [float(np.median(data["call_ns"][later & (data["repeat"] == i)]) / 1e6)
               for i in range(repeats)] if later.any() else []
    spread = (max(medians) / min(medians) - 1.0) if medians and min(medians) > 0 else 0.0
    best = _fastest(data["step"][later], data["call_ns"][later] / 1e6)
    iterations = data["iterations"].copy()
    iterations[iterations < 0] = np.nan
    ok = data["ok"].astype(bool)
    return {
        "solves": len(rows),
        "repeats": repeats,
        "success_rate": float(ok.mean()) if rows else None,
        "call_ms": summary(data["call_ns"][later] / 1e6, GEOMEAN_SHIFT_MS),
        "best_call_ms": summary(best[np.isfinite(best)], GEOMEAN_SHIFT_MS),
        "solve_ms": summary(data["solve_ns"][later] / 1e6, GEOMEAN_SHIFT_MS),
        "first_call_ms": summary(data["call_ns"][~later] / 1e6),
        "repeat_medians_ms": medians,
        "repeat_spread": spread,
        "warning": (f"repeat medians differ by {spread:.1%} (more than "
                    f"{REPEAT_SPREAD:.0%}): the machine was noisy") if spread > REPEAT_SPREAD
        else None,
        "iterations": summary(iterations),
        "objective_error": summary(data["objective_error"]),
        "u0_error": summary(data["u0_error"]),
        "primal_residual_rel": summary(data["primal_residual_rel"]),
        "dual_residual_rel": summary(data["dual_residual_rel"]),
        "duality_gap_rel": summary(data["duality_gap_rel"]),
    }


def performance_profile(
    times: dict[str, np.ndarray], taus: np.ndarray
) -> dict[str, list[float]]:
    """Dolan-More performance profiles: per solver, the share of QPs within ``tau`` of best.

    ``times`` maps each solver to its per-QP times, with ``inf`` for a failed solve; a QP
    no solver solved counts against all of them.
    """
    if not times:
        return {}
    table = np.vstack(list(times.values()))
    best = np.min(table, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = table / best
    return {name: [float(np.mean(row <= tau)) for tau in taus]
            for name, row in zip(times, ratios)}


def run_replay(
    trace_path: Path, out: Path, argv: list[str], solvers: list[str], modes: list[str],
    profiles: list[str], settings: dict[str, dict[str, Any]], repeats: int,
    say: Callable[[str], None],
) -> int:
    """``qpbench replay``: every combination, written as it goes; ``say`` reports."""
    trace = load_trace(trace_path)
    versions = {name: backend_class(name).version() for name in solvers}
    for name, values in settings.items():
        backend_class(name).check_settings(values)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ResultsError(f"cannot create output directory '{out}': {exc}") from exc
    meta = {**metadata(["qpbench", *argv], versions), "threads": 1, "trace": trace.case,
            "qps": len(trace), "repeats": repeats}
    with threadpool_limits(limits=1):
        ref = reference(trace)
        meta["reference_solver"] = ref.solver
        run = _Replay(trace, ref, list(itertools.product(solvers, modes, profiles)), settings,
                      out, meta)
        for repeat in range(repeats):  # interleaved: every combination once per repeat
            passes = run.start(repeat, say)
            run.take_turns(passes, repeat)
            if repeat == repeats - 1:
                for key in passes:
                    say(_line(key, run.entries[key]))
    say(f"wrote {out / 'replay.json'} and {out / 'replay.csv'}")
    return 0


class _Replay:
    """The combinations of one ``qpbench replay``, their rows and entries, and its files."""

    def __init__(self, trace: Trace, ref: Reference, combos: list[tuple[str, str, str]],
                 settings: dict[str, dict[str, Any]], out: Path, meta: dict[str, Any]) -> None:
        self.trace, self.ref, self.combos, self.settings = trace, ref, combos, settings
        self.out, self.meta = out, meta
        self.keys = [f"{solver}/{mode}/{profile}" for solver, mode, profile in combos]
        self.entries: dict[str, dict[str, Any]] = {}
        self.rows: dict[str, list[tuple]] = {key: [] for key in self.keys}

    def start(self, repeat: int, say: Callable[[str], None]) -> dict[str, ReplayPass]:
        """A fresh pass of every supported combination; the others are entered as such."""
        passes = {}
        for key, (solver, mode, profile) in zip(self.keys, self.combos):
            if self.entries.get(key, {}).get("status") == "unsupported":
                continue
            try:
                passes[key] = ReplayPass(self.trace, self.ref, solver, mode, profile,
                                         self.settings.get(solver), repeat)
            except Unsupported as exc:
                self.entries[key] = {"id": key, "status": "unsupported", "error": str(exc)}
                say(f"{key}: unsupported ({exc})")
        return passes

    def take_turns(self, passes: dict[str, ReplayPass], repeat: int) -> None:
        """Run the passes :data:`CHUNK` QPs at a time each, in turn; write now and then."""
        qps, written = len(self.trace), time.monotonic()
        with collector_paused():
            for start in range(0, qps, CHUNK):
                for key, one in passes.items():
                    self.rows[key].extend(one.solve(range(start, min(start + CHUNK, qps))))
                if time.monotonic() - written > WRITE_EVERY_S:
                    self.write(passes, repeat)
                    written = time.monotonic()
        self.write(passes, repeat)

    def write(self, passes: dict[str, ReplayPass], repeat: int) -> None:
        """Summarise the passes' rows so far and rewrite both files."""
        for key, (solver, mode, profile) in zip(self.keys, self.combos):
            if key in passes:
                self.entries[key] = {"id": key, "solver": solver, "mode": mode,
                                     "profile": profile, "status": "ok",
                                     **_summary(self.rows[key], repeat + 1)}
        _write(self.out, self.meta, self.keys, self.entries, self.rows, len(self.trace))


def _fastest(steps: np.ndarray, call_ms: np.ndarray, qps: int | None = None) -> np.ndarray:
    """Per QP (step), the fastest of its calls over the repeats; inf for a QP with none."""
    size = qps if qps is not None else int(steps.max(initial=-1)) + 1
    best = np.full(size, np.inf)
    np.minimum.at(best, steps.astype(int), call_ms)
    return best


def _best_times(rows: list[tuple], qps: int) -> np.ndarray:
    """Per QP, the fastest successful call over the repeats (inf when none succeeded)."""
    ok = [r for r in rows if r[3]]
    return _fastest(np.array([r[0] for r in ok], dtype=int),
                    np.array([r[8] / 1e6 for r in ok], dtype=float), qps)


TAUS = np.array([1.0, 1.25, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0, 50.0, 100.0])
"""Ratios to the best time at which the performance profiles are evaluated."""


def _write(out: Path, meta: dict[str, Any], keys: list[str],
           entries: dict[str, dict[str, Any]], rows: dict[str, list[tuple]], qps: int) -> None:
    done = [key for key in keys if key in entries]
    call_times = {key: _best_times(rows[key], qps) for key in done if rows[key]}
    doc = {"format": REPLAY_FORMAT, "version": REPLAY_VERSION, "meta": meta,
           "entries": [entries[key] for key in done],
           "performance_profile": {"tau": TAUS.tolist(),
                                   "share": performance_profile(call_times, TAUS)}}
    atomic_write(out / "replay.json", json.dumps(doc, indent=1, default=json_default).encode())
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(("id", *ROW_FIELDS))
    writer.writerows((key, *r) for key in done for r in rows[key])
    atomic_write(out / "replay.csv", buf.getvalue().encode())


def _line(key: str, e: dict[str, Any]) -> str:
    def fmt(x: Any, spec: str) -> str:
        return "-" if x is None else format(x, spec)

    text = (f"{key}: {e['success_rate']:.1%} solved within tolerance, call median "
            f"{fmt(e['call_ms']['median'], '.3f')} ms (p99 {fmt(e['call_ms']['p99'], '.3f')}"
            + (f"; best of {e['repeats']} repeats {fmt(e['best_call_ms']['median'], '.3f')}"
               if e["repeats"] > 1 else "") + "), "
            f"objective error median {fmt(e['objective_error']['median'], '.1e')}, "
            f"|u0 - u0_ref| max {fmt(e['u0_error']['max'], '.2e')}")
    return text + (f"; warning: {e['warning']}" if e["warning"] else "")
