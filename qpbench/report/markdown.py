"""The run report: Markdown with PNG figures, readable on GitHub, and the solver choice.

``write_report(DIR)`` reads ``results.json``, ``laps.npz``, ``solves.csv`` and, when the
run replayed a QP sequence, ``replay.json``, and writes ``DIR/report.md`` with its figures
in ``DIR/figures/``. It runs at the end of every ``qpbench run`` and again with
``qpbench report DIR``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from qpbench.errors import ResultsError
from qpbench.measure.residuals import GAP_STEPS
from qpbench.report import evidence_figures, figures, lap_figures
from qpbench.report.accuracy import accuracy_section
from qpbench.report.choice import call_ms, recommend, success_rate
from qpbench.report.evidence import failure_section, harness_section, limitations
from qpbench.report.forms_section import (
    calls_by_form,
    form_of,
    has_forms,
    structure_gain_section,
)
from qpbench.report.inputs import SolveTable, lap_traces, read_replay, read_traces, solve_tables
from qpbench.report.lap_figures import Flown, solver_colours
from qpbench.report.openloop import REPLAY_STEMS, openloop_section
from qpbench.report.realtime import realtime_section
from qpbench.report.safe_set_growth import growth_figures, growth_section
from qpbench.report.sweep_section import sweep_section
from qpbench.report.vehicle import vehicle_section
from qpbench.report.yardstick import read_yardstick, yardstick_section
from qpbench.results.files import atomic_write, load_results
from qpbench.results.laps import finished_times, lap_time, last_lap_time
from qpbench.untrusted import shown as quoted
from qpbench.world.drone import DT
from qpbench.world.track import Track
from qpbench.world.track_file import load_track, parse_track


def write_report(out: Path) -> Path:
    """Render ``out/report.md`` and its figures from the run's files.

    Every file is checked before a figure is drawn: a damaged one is a
    :class:`~qpbench.errors.QPBenchError` of one line naming it, and nothing is written.
    """
    doc = load_results(out)
    cases, meta = doc["cases"], doc["meta"]
    traces = read_traces(out / "laps.npz")
    shown = [Flown(label, c["controller"], c["solver"],
                   lap_traces(traces, c["id"], lap, out / "laps.npz"))
             for label, c, lap in _shown_laps(cases)]
    tables = solve_tables(_solves_file(out), {c["id"] for c in cases})
    calls = {c: t.call_ms for c, t in tables.items()}
    accuracy = {c: float(np.nanmedian(t.residual)) if np.isfinite(t.residual).any()
                else float("nan") for c, t in tables.items()}
    replays = [r for r in (read_replay(out / f"{stem}.json") for stem in REPLAY_STEMS) if r]
    track = _track(meta, cases, out)
    optimal = read_yardstick(out, track, meta)
    fig_dir = out / "figures"
    try:
        fig_dir.mkdir(exist_ok=True)
    except OSError as exc:
        raise ResultsError(f"cannot create {quoted(fig_dir)}: {exc.strerror or exc}") from exc
    drawn = _figures(track, cases, shown, tables, replays, fig_dir,
                     optimal.lap_time_s if optimal else None)
    drawn.update(growth_figures(cases, meta, fig_dir))
    lines = _header(meta) + _summary_table(cases, accuracy) + _settings_section(cases)
    lines += yardstick_section(optimal, cases) + vehicle_section(cases, meta)
    lines += growth_section(cases, meta)
    lines += structure_gain_section(cases) + recommend(cases, accuracy, meta, calls, replays)
    lines += _figure_section(drawn, out) + sweep_section(meta, cases, fig_dir, out)
    lines += realtime_section(cases, calls, _cores(meta)) + openloop_section(replays)
    lines += failure_section(cases) + accuracy_section(cases, replays)
    lines += harness_section(cases, tables) + limitations(cases, replays, meta) + _reading()
    path = out / "report.md"
    atomic_write(path, "\n".join(lines).encode())
    return path


def _solves_file(out: Path) -> Path:
    """``solves.csv``, or where only a gzipped copy is kept (the example) ``solves.csv.gz``."""
    plain = out / "solves.csv"
    packed = out / "solves.csv.gz"
    return packed if not plain.exists() and packed.exists() else plain


def _track(meta: dict[str, Any], cases: list[dict[str, Any]], out: Path) -> Track:
    """The run's track: as stored in its metadata, else the first case's by name."""
    if "track" in meta:
        return parse_track(meta["track"], f"{quoted(out / 'results.json')} (meta.track)",
                           flown=False)
    if not cases:
        raise ResultsError(f"{quoted(out / 'results.json')} names no track: no case, no meta.track")
    return load_track(cases[0]["track"])


def _shown_laps(cases: list[dict[str, Any]]) -> list[tuple[str, dict[str, Any], int]]:
    """(label, case, lap) of the laps the paper's figures show: LQR, MPC, LMPC's last.

    Every case that flew a lap is shown: one line per solver.
    """
    shown = []
    for controller in ("lqr", "mpc", "lmpc"):
        for case in (c for c in cases if c["controller"] == controller and c["laps"]):
            lap = len(case["laps"])
            parts = [controller, f"lap {lap}" if controller == "lmpc" else "",
                     case["solver"] or "", case["mode"] if case["mode"] != "hot" else "",
                     case["profile"] if case["profile"] not in (None, "default") else "",
                     case["constraints"] or ""]
            shown.append((" ".join(p for p in parts if p), case, lap))
    return shown


def _lap_calls(shown: list[Flown], cases: list[dict[str, Any]],
               tables: dict[str, SolveTable]) -> dict[str, np.ndarray]:
    """Per shown lap with a solver, its calls (ms) by step from the lap's start (NaN: none)."""
    by_label = {label: (c, lap) for label, c, lap in _shown_laps(cases)}
    steps = {}
    for flown in shown:
        case, lap = by_label[flown.label]
        t = tables.get(case["id"])
        if flown.solver is None or t is None:
            continue
        mine = (t.lap == lap) & np.isfinite(t.step) & (t.step >= 0)
        if not mine.any():
            continue
        calls = np.full(int(t.step[mine].max()) + 1, np.nan)
        calls[t.step[mine].astype(int)] = t.call_ms[mine]
        steps[flown.label] = calls
    return steps


def _figures(track: Track, cases: list[dict[str, Any]], shown: list[Flown],
             tables: dict[str, SolveTable], replays: list[dict[str, Any]],
             fig_dir: Path, optimal_s: float | None = None) -> dict[str, Path]:
    colours = solver_colours([c["solver"] for c in cases])
    margin = max((c.get("margin_m") or 0.0 for c in cases), default=0.0)
    drawn = {"track": lap_figures.track_3d(track, shown, colours, margin,
                                           fig_dir / "track.png")}
    curves = {c["id"]: [float("nan") if t is None else t for t in map(lap_time, c["laps"])]
              for c in cases if c["controller"] == "lmpc" and c["laps"]}
    lqr = next((lap_time(c["laps"][0]) for c in cases
                if c["controller"] == "lqr" and c["laps"]), None)
    if curves:
        drawn["learning"] = figures.learning_curves(curves, lqr, fig_dir / "learning.png",
                                                    optimal_s)
        drawn["excursion"] = figures.excursions(_excursions(cases), fig_dir / "excursion.png")
    if shown:
        bounds, length = (track.half_width, track.half_height), track.length
        drawn["deviation"] = lap_figures.deviations(shown, colours, bounds, length,
                                                    fig_dir / "deviation.png")
        drawn["speed"] = lap_figures.speeds(shown, colours, length, fig_dir / "speed.png")
    drawn.update(_evidence_figures(cases, shown, tables, replays, colours, track, fig_dir))
    return drawn


def _excursions(cases: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per LMPC case, each lap's largest excursion outside the tube (m; NaN: not recorded)."""
    def metres(lap: dict[str, Any]) -> float:
        value = lap.get("max_track_violation_m")
        return float(value) if isinstance(value, (int, float)) else float("nan")
    return {c["id"]: [metres(lap) for lap in c["laps"]]
            for c in cases if c["controller"] == "lmpc" and c["laps"]}


def _evidence_figures(cases: list[dict[str, Any]], shown: list[Flown],
                      tables: dict[str, SolveTable], replays: list[dict[str, Any]],
                      colours: dict[str | None, str], track: Track,
                      fig_dir: Path) -> dict[str, Path]:
    """The solve-time figures: distributions, per lap, along a lap, profile, accuracy."""
    drawn = {}
    calls = {c: t.call_ms for c, t in tables.items()}
    if calls:
        drawn["solve_times"] = figures.solve_times(calls, fig_dir / "solve_times.png", colours)
    if has_forms(cases):
        drawn["forms"] = calls_by_form(cases, fig_dir / "calls_by_form.png")
    if any(c["controller"] == "lmpc" and c["id"] in tables for c in cases):
        drawn["per_lap"] = evidence_figures.calls_per_lap(cases, tables, colours,
                                                          fig_dir / "calls_per_lap.png")
    steps = _lap_calls(shown, cases, tables)
    if steps:
        drawn["along_lap"] = evidence_figures.calls_along_lap(
            shown, steps, colours, track, fig_dir / "calls_along_lap.png")
    if replays and replays[0]["performance_profile"]["share"]:
        profile = replays[0]["performance_profile"]
        drawn["profile"] = figures.performance_profile(profile["tau"], profile["share"],
                                                       fig_dir / "profile.png")
    if any(e["status"] == "ok" for r in replays for e in r["entries"]):
        drawn["accuracy_time"] = evidence_figures.accuracy_vs_time(
            replays, colours, fig_dir / "accuracy_time.png")
    return drawn


def _cores(meta: dict[str, Any]) -> int | None:
    """The machine's core count, where the file gives one."""
    cores = (meta.get("machine") or {}).get("cores")
    return cores if isinstance(cores, int) and not isinstance(cores, bool) and cores > 0 else None


def _header(meta: dict[str, Any]) -> list[str]:
    machine = meta["machine"]
    versions = ", ".join(f"{k} {v}" for k, v in meta.get("solver_versions", {}).items())
    return [
        "# qpbench report", "",
        f"- command: `{' '.join(meta['command'])}`",
        f"- machine: {machine['cpu']}, {machine['cores']} cores, {machine['system']} "
        f"{machine['release']}; BLAS threads pinned to {meta.get('threads', 'unknown')}",
        f"- qpbench {meta['qpbench_version']}"
        f"{' (commit ' + meta['qpbench_commit'][:12] + ')' if meta.get('qpbench_commit') else ''}"
        f", Python {meta['python']}, "
        f"NumPy {meta['numpy']}; solvers: {versions or 'none'}",
        f"- started {meta['start_time']}", "",
    ] + ([f"**Measured under parallel load**: {meta.get('jobs', 'several')} cases ran side "
          "by side, so "
          "their times are not those of a quiet machine.", ""]
         if meta.get("parallel_load") else [])


def _fmt(value: Any, spec: str = ".2f") -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return format(value, spec)


def _summary_table(cases: list[dict[str, Any]], accuracy: dict[str, float]) -> list[str]:
    lines = ["## Cases", "",
             "| case | status | laps | last lap s | best lap s | max out m | solved % | "
             "call median / p99 / max ms | iterations (median) | residual (median) | "
             "failures | longest streak | over 50 ms | form |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        laps, s = c["laps"], c["solves"]
        times = finished_times(c)
        out = max((lap["max_track_violation_m"] for lap in laps), default=None)
        call = {k: call_ms(c, k) for k in ("median", "p99", "max")} if s["count"] else {}
        status = c["status"] if not c["error"] else f"{c['status']}: {c['error']}"
        if c.get("guarded"):
            status += " (guarded)"
        lines.append(
            f"| {c['id']} | {status} | {len(laps)} | "
            f"{_fmt(last_lap_time(c))} | "
            f"{_fmt(min(times) if times else None)} | {_fmt(out, '.3f')} | "
            f"{_fmt(100 * success_rate(c) if s['count'] else None, '.1f')} | "
            f"{_fmt(call.get('median'), '.2f')} / {_fmt(call.get('p99'), '.2f')} / "
            f"{_fmt(call.get('max'), '.1f')} | {_fmt(s['iterations'].get('median'), '.0f')} | "
            f"{_fmt(accuracy.get(c['id']), '.1e')} | {s['failed']} | "
            f"{max((lap['max_failure_streak'] for lap in laps), default=0)} | "
            f"{s.get('deadline_misses', '-')} | {form_of(c)} |")
    return lines + ["", "Residual: the median over the solves of the larger of the relative "
                    "primal and dual residuals, computed by the harness. Failures: solves the "
                    "harness rejected (each row, variable and gap against its own scale); "
                    "what a failed step applied is in the accuracy section.", "",
                    *_guarded(cases)]


def _guarded(cases: list[dict[str, Any]]) -> list[str]:
    """Why each guarded case was flown again, and what that does to its figures."""
    guarded = [c for c in cases if c.get("guarded")]
    if not guarded:
        return []
    lines = ["Guarded cases were flown again from the start with each solve in a guard "
             "process, which stops a solve that gives no answer within the solve limit "
             "(one failed step) and outlives a solver's crash. Their solves are timed in "
             "that process; the round trip to it counts as harness overhead.", ""]
    lines += [f"- {c['id']}: {c['guarded']}" for c in guarded]
    return [*lines, ""]


_CAPTIONS = {
    "track": "Fig. 1: the track, its tube (and the safe form's margin) and every lap flown: "
             "LQR, each solver's MPC lap and last LMPC lap (equal axes).",
    "learning": "Fig. 2: LMPC lap times, each case learning from the LQR lap, a colour per "
                "solver (its second case dashed; black dashed: the time-optimal lap, when the "
                "run has one).",
    "excursion": "LMPC's largest excursion outside the tube in each lap, per case: the "
                 "price of Fig. 2's lap times where they leave the tube (0: inside it).",
    "growth": "LMPC's median backend call against the safe set's size L x K_SS (log-log), "
              "with each solver setting's fitted exponent.",
    "deviation": "Fig. 3: lateral and vertical deviation along the track, a panel per "
                 "controller, a line per solver.",
    "speed": "Fig. 4: speed along the track, a panel per controller, a line per solver.",
    "solve_times": "Backend call per step, every case (closed loop: each flies its own laps).",
    "forms": "The solver's time a step (backend call + the form's work) per solver and QP "
             "form: median and p99, a panel per controller and constraint form.",
    "per_lap": "Backend call per LMPC lap: median (solid) and p99 (dotted).",
    "along_lap": "Backend call along the lap against path length s (shaded: the arcs).",
    "profile": "Performance profile on the replayed MPC QP sequence (identical QPs for all).",
    "accuracy_time": "Accuracy against time on the replayed QPs, per solver and profile.",
}


def _settings_section(cases: list[dict[str, Any]]) -> list[str]:
    """The settings each solver ran with, per profile (older results lack them)."""
    seen: dict[tuple[str, str], str] = {}
    for c in cases:
        if c.get("solver") and c.get("settings") is not None:
            text = ", ".join(f"`{k}={v}`" for k, v in sorted(c["settings"].items()))
            seen.setdefault((c["solver"], c.get("profile") or "default"), text or "none")
    if not seen:
        return []
    lines = ["## Solver settings", "",
             "Pinned by the backend, then the profile's tolerances, then `--set`:", "",
             "| solver | profile | settings |", "|---|---|---|"]
    lines += [f"| {solver} | {profile} | {text} |" for (solver, profile), text in seen.items()]
    return lines + [""]


def _figure_section(drawn: dict[str, Path], out: Path) -> list[str]:
    lines = ["## Figures", ""]
    for key, path in drawn.items():
        lines += [f"![{_CAPTIONS[key]}]({path.relative_to(out).as_posix()})", "",
                  f"*{_CAPTIONS[key]}*", ""]
    return lines


def _reading() -> list[str]:
    return ["## How to read this report", "",
            "Lap times are steps x 0.05 s. *max out* is the largest distance outside the "
            "tube on a lap; a lap time means little without it. *solved %* counts the "
            "solves that reported success and that the harness accepted: no row off by more "
            "than the profile's tolerance (1e-3 by default) of its size, no variable's "
            "stationarity off by more than that of its terms, no answer more than "
            f"{GAP_STEPS:g} step(s) ({GAP_STEPS * DT:g} s) of lap time above its dual "
            "bound (where the QP counts lap time). A failed step applied its "
            "answer when its planned inputs held their bounds (`--on-failure answer`), "
            "else the shifted previous plan. In the "
            "closed loop each solver flies its own laps, so its QPs differ from the "
            "others'; the open-loop table, when present, compares identical QPs.", ""]
