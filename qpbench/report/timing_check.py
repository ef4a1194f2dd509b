r"""The timing check of ``qpbench compare``: normalised best-of-repeats call times.

``benchmarks/timing.py`` writes ``timing.json`` (format ``qpbench-timing``, version 1):
for each backend the median over a fixed window of QPs of each QP's fastest call over
interleaved repeats, ``best_ms``, and that figure over a calibration workload measured in
the same turns on the same machine, ``normalised``, with the machine's load before and
after. Two such files are compared backend by backend:

.. math::

    r = \frac{t_\text{new} / c_\text{new}}{t_\text{base} / c_\text{base}}

where ``t`` is ``best_ms`` and ``c`` the calibration's; a backend regresses when
``r > limit`` and has improved when ``r < 1 / limit``.

The default limit, :data:`DEFAULT_LIMIT`, is set from the run-to-run spread measured on
this machine (2 cores, both busy with another experiment: 1-minute load 3.1 to 4.2)
over 11 measurements of identical code at c5d6eee (20 repeats, turns of 10 QPs): the
largest ratio between two of them was 1.031 (PIQP) and 1.036 (OSQP) normalised, 1.096
and 1.111 raw. A limit of 1.25 is about as far above that spread as a 1.5x slowdown is
above it: identical code fails only on noise 1.21 times the largest seen, a 1.5x
slowdown passes only on noise 1.2 times. See docs/measurements.md (The timing check) for
the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench.errors import ResultsError
from qpbench.results.readers import Unreadable, read_json
from qpbench.untrusted import shown

TIMING_FILE = "timing.json"
TIMING_FORMAT, TIMING_VERSION = "qpbench-timing", 1
DEFAULT_LIMIT = 1.25
"""The largest ratio of normalised times that passes (measured spread: module doc)."""


@dataclass(frozen=True)
class TimingOutcome:
    """One backend's normalised ratio, and the verdict at a limit."""

    id: str
    ratio: float
    raw_ratio: float
    limit: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.limit) and self.limit > 1.0):
            raise ValueError(f"limit must be a finite ratio above 1, got {self.limit}")

    @property
    def regressed(self) -> bool:
        """Slower than the limit allows."""
        return self.ratio > self.limit

    @property
    def improved(self) -> bool:
        """Faster by more than the limit's inverse."""
        return self.ratio < 1.0 / self.limit

    def line(self) -> str:
        """The outcome in words, for the text report."""
        text = (f"{self.id}: normalised best call {self.ratio:.3f}x "
                f"(raw {self.raw_ratio:.3f}x)")
        if self.regressed:
            return f"{text}; {self.ratio:.2f}x slower (limit {self.limit:g}x)"
        if self.improved:
            return f"{text}; {1 / self.ratio:.2f}x faster (limit {self.limit:g}x)"
        return text


def find_timing(path: Path) -> Path | None:
    """The ``timing.json`` beside a results file or in a results directory, if any."""
    where = (path if path.is_dir() else path.parent) / TIMING_FILE
    return where if where.is_file() else None


def load_timing(path: Path) -> dict[str, Any]:
    """Read and check a ``timing.json``; :class:`ResultsError` in one line if it is not one."""
    try:
        doc = read_json(path)
    except (OSError, Unreadable) as exc:
        raise ResultsError(f"timing {shown(path)} is unreadable: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != TIMING_FORMAT:
        raise ResultsError(f"{shown(path)} is not a qpbench timing file")
    if doc.get("version") != TIMING_VERSION:
        raise ResultsError(f"timing {shown(path)} has format version {str(doc.get('version'))[:20]}"
                           f"; this qpbench reads version {TIMING_VERSION}")
    entries = doc.get("entries")
    calibration = doc.get("calibration")
    if not (isinstance(entries, list) and isinstance(calibration, dict)
            and _positive(calibration.get("best_ms"))
            and all(isinstance(e, dict) and isinstance(e.get("id"), str)
                    and _positive(e.get("best_ms")) for e in entries)):
        raise ResultsError(f"timing {shown(path)} is damaged: it needs a calibration and entries "
                           "with an id and a positive best_ms")
    return doc


def _positive(value: Any) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0)


def normalised(doc: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """Per backend id, its ``(best_ms / calibration best_ms, best_ms)``."""
    c = float(doc["calibration"]["best_ms"])
    return {e["id"]: (float(e["best_ms"]) / c, float(e["best_ms"])) for e in doc["entries"]}


def compare_timing(base: dict[str, Any], new: dict[str, Any],
                   limit: float = DEFAULT_LIMIT) -> tuple[list[TimingOutcome], list[str]]:
    """Every backend of ``base`` against ``new``; and the ids missing from ``new``."""
    b, n = normalised(base), normalised(new)
    outcomes = [TimingOutcome(key, n[key][0] / b[key][0], n[key][1] / b[key][1], limit)
                for key in b if key in n]
    return outcomes, [key for key in b if key not in n]


def other_machine(base: dict[str, Any], new: dict[str, Any]) -> str | None:
    """Why two timings cannot be compared (measured on different machines), or None.

    The calibration cancels a machine's speed, not its kind: another CPU has other caches
    and may favour one solver over the calibration. A machine is its CPU model and core
    count; a file that does not say is taken as the same machine.
    """
    def machine(doc: dict[str, Any]) -> tuple[Any, Any] | None:
        meta = doc.get("meta")
        found = meta.get("machine") if isinstance(meta, dict) else None
        return (found.get("cpu"), found.get("cores")) if isinstance(found, dict) else None

    b, n = machine(base), machine(new)
    if b is None or n is None or b == n:
        return None
    return f"measured on different machines ({b[0]}, {b[1]} cores vs {n[0]}, {n[1]} cores)"


def load_line(doc: dict[str, Any]) -> str:
    """The measurement's conditions in a line: load before and after, calibration, slowdown."""
    meta: dict[str, Any] = doc["meta"] if isinstance(doc.get("meta"), dict) else {}
    before, after = meta.get("load_before"), meta.get("load_after")
    load = (f"load {before[0]:.2f} -> {after[0]:.2f}"
            if isinstance(before, list) and isinstance(after, list) and before and after
            and all(isinstance(x, (int, float)) for x in (before[0], after[0]))
            else "load unknown")
    injected = meta.get("injected_slowdown")
    return (f"{load}, calibration {doc['calibration']['best_ms']:.4f} ms"
            + (f", injected slowdown {injected}" if injected else ""))
