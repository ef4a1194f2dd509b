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

import itertools
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from qpbench.errors import QPBenchError, ResultsError, SolverNotAvailable, Unsupported
from qpbench.measure.acceptance import failure_reason, reference_reason, suboptimality
from qpbench.measure.replay_summary import ReplayRow, replay_line, summarise, write_replay
from qpbench.measure.residuals import ResidualChecker
from qpbench.measure.stats import collector_paused
from qpbench.measure.trace import Trace, load_trace
from qpbench.results.files import metadata
from qpbench.results.outdir import Claim, claim
from qpbench.solvers import SolveResult, Status, backend_class, builds, make_backend
from qpbench.solvers import versions as solver_versions
from qpbench.solvers.forms import build_form, replay_form, with_form
from qpbench.untrusted import shown

REFERENCE_SOLVERS = ("piqp", "clarabel")
REPLAY_FILES = ("replay.json", "replay.csv")
"""What a replay writes in its directory."""
CHUNK = 50
"""QPs one combination solves before the next takes its turn, within a repeat."""
WRITE_EVERY_S = 60.0
"""How often a long replay rewrites its files with what it has so far."""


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
        qp, checker = backend.qp, ResidualChecker(backend.qp, trace.step_cost)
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
    settings: dict[str, Any] | None = None, repeats: int = 2, form: str | None = None,
) -> tuple[list[ReplayRow], dict[str, Any]]:
    """Replay ``trace`` with one backend ``repeats`` times; return its rows and summary.

    ``form`` names the QP form the backend is handed (default: the replay's own choice,
    :func:`~qpbench.solvers.forms.replay_form`).
    """
    rows: list[ReplayRow] = []
    for repeat in range(repeats):
        rows.extend(replay_pass(trace, ref, solver, mode, profile, settings, repeat, form))
    return rows, summarise(rows, repeats)


class ReplayPass:
    """One pass of one combination over a trace, from a fresh backend, solved in chunks."""

    def __init__(
        self, trace: Trace, ref: Reference, solver: str, mode: str, profile: str,
        settings: dict[str, Any] | None, repeat: int, form_name: str | None = None,
    ) -> None:
        self.trace, self.ref, self.repeat = trace, ref, repeat
        self.qp = trace.qp()
        form = replay_form(backend_class(solver).capabilities.forms, self.qp) \
            if form_name is None else build_form(form_name, self.qp)
        native = make_backend(solver, form.qp, mode=mode, profile=profile, settings=settings,
                              form=form.name)
        self.backend = with_form(native, form)  # the sparse form: the backend itself
        self.checker = ResidualChecker(self.qp, trace.step_cost)
        self.tol = native.accept_tolerance

    def solve(self, steps: range) -> list[ReplayRow]:
        """Solve the QPs ``steps`` (the next ones of the pass), a row each."""
        trace, backend, rows = self.trace, self.backend, []
        for k in steps:
            update = trace.update(k)
            self.qp.apply(update)
            t0 = time.perf_counter_ns()
            try:
                result = backend.solve(update, trace.hint(k))
            except Exception as exc:  # a crash is one failed solve
                result = SolveResult.crashed(exc)
            call_ns = time.perf_counter_ns() - t0
            if result.call_ns is not None:
                call_ns = result.call_ns  # a form's backend: the call without the form's work
            rows.append(_row(trace, self.ref, self.checker, self.tol, k, self.repeat, result,
                             call_ns))
        return rows


def replay_pass(
    trace: Trace, ref: Reference, solver: str, mode: str, profile: str,
    settings: dict[str, Any] | None, repeat: int, form: str | None = None,
) -> list[ReplayRow]:
    """Solve every QP of ``trace`` once with a fresh backend, a row each."""
    with collector_paused():
        return ReplayPass(trace, ref, solver, mode, profile, settings, repeat, form).solve(
            range(len(trace)))


def _row(trace: Trace, ref: Reference, checker: ResidualChecker, tol: float, k: int,
         repeat: int, r: SolveResult, call_ns: int) -> ReplayRow:
    """The row of QP ``k``: the answer judged by the harness's rule and the reference.

    Besides the harness's rules, the answer's objective may sit no further above the
    reference's than the gap rule allows (:func:`~qpbench.measure.acceptance.reference_reason`).
    """
    head = (k, repeat, r.status.value)
    times = (r.iterations, r.setup_ns, r.update_ns, r.solve_ns, call_ns)
    if r.x is None:
        reason = failure_reason(r, None, tol)
        return ReplayRow(*head, False, *times, *(float("nan"),) * 9, reason)
    res = checker(r.x, r.y)
    f_ref = ref.objective[k]
    excess = suboptimality(res.objective, f_ref, checker.step_cost)
    reason = (failure_reason(r, res, tol, checker.layout)
              or reference_reason(excess, checker.step_cost is not None, tol))
    return ReplayRow(
        *head, not reason, *times, res.objective,
        abs(res.objective - f_ref) / max(1.0, abs(f_ref)),
        float(np.max(np.abs(_u0(trace, r.x) - ref.u0[k]))), res.primal_rel, res.dual_rel,
        res.gap_rel, res.row_violation, res.gap_steps, excess, reason,
    )


def run_replay(
    trace_path: Path, out: Path, argv: list[str], solvers: list[str], modes: list[str],
    profiles: list[str], settings: dict[str, dict[str, Any]], repeats: int,
    say: Callable[[str], None], *, overwrite: bool = False, claimed: bool = False,
    stem: str = "replay",
) -> int:
    """``qpbench replay``: every combination, written as it goes; ``say`` reports.

    ``out`` is claimed for the replay (:func:`~qpbench.results.outdir.claim`), and a
    replay already in it is kept unless ``overwrite``; a caller that holds ``out``
    already (a run replaying its own lap into its own directory) says ``claimed``.
    The files are ``out/{stem}.json`` and ``out/{stem}.csv``.
    """
    trace = load_trace(trace_path)
    versions = solver_versions(solvers)
    for name, values in settings.items():
        backend_class(name).check_settings(values)
    with nullcontext() if claimed else _claim(out, overwrite, stem):
        meta = {**metadata(["qpbench", *argv], versions, builds(solvers)), "threads": 1,
                "trace": trace.case,
                "qps": len(trace), "repeats": repeats, "step_cost": trace.step_cost,
                "sizes": problem_sizes(trace)}
        _replay_all(trace, out, meta, list(itertools.product(solvers, modes, profiles)),
                    settings, repeats, say, stem)
    say(f"wrote {out / (stem + '.json')} and {out / (stem + '.csv')}")
    return 0


def problem_sizes(trace: Trace) -> dict[str, int]:
    """The replayed QPs' sizes: variables, rows, stored nonzeros of P (upper) and A."""
    a = trace.arrays
    return {"variables": int(trace.meta["n"]), "rows": int(trace.meta["m"]),
            "nnz_P": int(a["P_indices"].size), "nnz_A": int(a["A_indices"].size)}


def _claim(out: Path, overwrite: bool, stem: str = "replay") -> Claim:
    """``out`` claimed for a replay; refused when it holds one already, unless ``overwrite``."""
    held = claim(out)
    old = [name for name in (f"{stem}.json", f"{stem}.csv") if (out / name).exists()]
    if old and not overwrite:
        held.release()
        raise ResultsError(f"{shown(out)} already holds a replay ({', '.join(old)}): --overwrite "
                           "replaces it, or choose another --out")
    return held


def _replay_all(trace: Trace, out: Path, meta: dict[str, Any],
                combos: list[tuple[str, str, str]], settings: dict[str, dict[str, Any]],
                repeats: int, say: Callable[[str], None], stem: str = "replay") -> None:
    """Replay every combination ``repeats`` times, interleaved, writing as it goes.

    The reference solver's version is kept, and whether it is a contestant as well.
    """
    with threadpool_limits(limits=1):
        ref = reference(trace)
        meta["reference_solver"] = ref.solver
        meta["reference_version"] = backend_class(ref.solver).version()
        meta["reference_contestant"] = any(solver == ref.solver for solver, _, _ in combos)
        run = _Replay(trace, ref, combos, settings, out, meta, stem)
        for repeat in range(repeats):  # interleaved: every combination once per repeat
            passes = run.start(repeat, say)
            run.take_turns(passes, repeat)
            if repeat == repeats - 1:
                for key in passes:
                    say(replay_line(key, run.entries[key]))


class _Replay:
    """The combinations of one ``qpbench replay``, their rows and entries, and its files."""

    def __init__(self, trace: Trace, ref: Reference, combos: list[tuple[str, str, str]],
                 settings: dict[str, dict[str, Any]], out: Path, meta: dict[str, Any],
                 stem: str = "replay") -> None:
        self.trace, self.ref, self.combos, self.settings = trace, ref, combos, settings
        self.out, self.meta, self.stem = out, meta, stem
        self.keys = [f"{solver}/{mode}/{profile}" for solver, mode, profile in combos]
        self.entries: dict[str, dict[str, Any]] = {}
        self.rows: dict[str, list[ReplayRow]] = {key: [] for key in self.keys}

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
                                     **summarise(self.rows[key], repeat + 1)}
        write_replay(self.out, self.meta, self.keys, self.entries, self.rows,
                     len(self.trace), self.stem)


