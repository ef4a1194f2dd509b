"""``qpbench history DIR...``: one metric's trend over a series of results, in the order given.

Each DIR is a run's output directory (or its ``results.json``), typically one per commit.
A metric gives one value per case (or, for ``normalised-call``, per backend of the run's
``timing.json``); the trend is drawn as one line per case over the runs, with a gap where
a run lacks the case, and printed as a table. The figure is a
:class:`matplotlib.figure.Figure` on its own Agg canvas.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from qpbench.errors import ConfigError, ResultsError
from qpbench.report.choice import call_ms
from qpbench.report.palette import line_styles
from qpbench.report.timing_check import find_timing, load_timing, normalised
from qpbench.results.files import atomic_write, load_results
from qpbench.results.laps import last_lap_time
from qpbench.untrusted import shown


def _calls(key: str) -> Callable[[dict[str, Any]], float | None]:
    def value(case: dict[str, Any]) -> float | None:
        return call_ms(case, key) if case["solves"]["count"] else None
    return value


def _last_lap(case: dict[str, Any]) -> float | None:
    return last_lap_time(case)


def _failed(case: dict[str, Any]) -> float | None:
    return float(case["solves"]["failed"]) if case["solves"]["count"] else None


def _success(case: dict[str, Any]) -> float | None:
    rate = case["solves"].get("success_rate")
    return 100.0 * rate if isinstance(rate, (int, float)) and case["solves"]["count"] else None


def _excursion(case: dict[str, Any]) -> float | None:
    return max((lap["max_track_violation_m"] for lap in case["laps"]), default=None)


METRICS: dict[str, tuple[str, Callable[[dict[str, Any]], float | None] | None]] = {
    "median-call": ("median backend call (ms)", _calls("median")),
    "p99-call": ("p99 backend call (ms)", _calls("p99")),
    "last-lap": ("last lap time (s)", _last_lap),
    "failed-solves": ("failed solves", _failed),
    "success-rate": ("solves within tolerance (%)", _success),
    "excursion": ("largest excursion outside the tube (m)", _excursion),
    "normalised-call": ("best call over the calibration (timing.json)", None),
}
"""Each metric's label and how it is read from a case (None: from ``timing.json``)."""


@dataclass(frozen=True)
class History:
    """One metric over a series of runs: a label per run, a series per case."""

    metric: str
    runs: list[str]
    series: dict[str, list[float | None]]


def _label(path: Path, doc: dict[str, Any]) -> str:
    """A run's label: its directory's name and the commit it was installed from."""
    meta = doc.get("meta") if isinstance(doc.get("meta"), dict) else {}
    commit = meta.get("qpbench_commit") if isinstance(meta, dict) else None
    name = (path if path.is_dir() else path.parent).name or str(path)
    return f"{name} ({commit[:12]})" if isinstance(commit, str) and commit else name


def _values(path: Path, metric: str) -> tuple[str, dict[str, float | None]]:
    """One run's label and its value of ``metric`` per case (or per timed backend)."""
    doc = load_results(path)
    read = METRICS[metric][1]
    if read is not None:
        return _label(path, doc), {c["id"]: read(c) for c in doc["cases"]}
    timing = find_timing(path)
    if timing is None:
        raise ResultsError(f"{shown(path)} has no timing.json (metric normalised-call needs one: "
                           "python benchmarks/timing.py --out DIR)")
    return _label(path, doc), {k: v for k, (v, _) in normalised(load_timing(timing)).items()}


def history(paths: list[Path], metric: str) -> History:
    """``metric`` over the runs ``paths``, in their order."""
    if metric not in METRICS:
        raise ConfigError(f"unknown metric {shown(metric)}: one of {', '.join(METRICS)}")
    if not paths:
        raise ConfigError("history needs at least one results directory")
    runs, per_run = [], []
    for path in paths:
        label, values = _values(path, metric)
        runs.append(label)
        per_run.append(values)
    keys = list(dict.fromkeys(k for values in per_run for k in values))
    series = {k: [values.get(k) for values in per_run] for k in keys}
    return History(metric, runs, {k: v for k, v in series.items()
                                  if any(x is not None for x in v)})


def table(h: History) -> list[str]:
    """The trend as text: a column per run (``#1``...), a row per case, then the runs."""
    width = max((len(k) for k in h.series), default=4)
    cols = [f"#{i}" for i in range(1, len(h.runs) + 1)]
    lines = [f"{METRICS[h.metric][0]}:",
             "  ".join([" " * width, *(c.rjust(10) for c in cols)]).rstrip()]
    for key, values in h.series.items():
        cells = ["-" if v is None or not math.isfinite(v) else f"{v:.4g}" for v in values]
        lines.append("  ".join([key.ljust(width), *(c.rjust(10) for c in cells)]))
    lines += [f"{c}: {run}" for c, run in zip(cols, h.runs)]
    return lines


def draw(h: History, path: Path) -> Path:
    """The trend as a figure: one line per case over the runs, written to ``path``."""
    fig = Figure(figsize=(max(6.0, 0.9 * len(h.runs) + 3.0), 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    xs = list(range(1, len(h.runs) + 1))
    styles = line_styles(h.series)
    for key, values in h.series.items():
        ys = [math.nan if v is None else v for v in values]
        colour, dash = styles[key]
        ax.plot(xs, ys, marker="o", label=key, color=colour, ls=dash)
    ax.set_xticks(xs, [f"#{x}" for x in xs])
    ax.set_xlabel("run, in the order given (see the table for each one)")
    ax.set_ylabel(METRICS[h.metric][0])
    ax.set_title(f"{h.metric} over {len(h.runs)} runs")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix[1:].lower() or "png", dpi=110)
    atomic_write(path, buf.getvalue())
    return path
