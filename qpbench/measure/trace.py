"""QP traces: the exact QP sequence of a closed-loop case, recorded once and replayable.

A trace is one ``.npz`` file (format ``qpbench-trace``, version 1), read with
``allow_pickle=False``. It holds the fixed pattern once and then, per step, only what the
step changed, and the warm-start hint the solver was given:

``meta``
    JSON: format, version, qpbench version, the case, ``n``, ``m``, the step count, the
    layout (every variable and row block) and the formulation's ``step_cost`` (objective
    units per step of lap time, null where it has none; a trace without it has none);
``P_indptr``, ``P_indices``, ``P_data``, ``A_indptr``, ``A_indices``, ``A_changing``
    the pattern (``P`` as its upper triangle) and where the changing ``A`` entries sit;
``A_data``, ``q0``, ``l0``, ``u0``
    the values of the first step;
``q_cols``, ``l_cols``, ``u_cols`` and ``q_vals``, ``l_vals``, ``u_vals``
    the entries of ``q``, ``l`` and ``u`` that change during the trace, and their value at
    every step (steps x entries);
``A_vals``
    the changing ``A`` entries at every step, in pattern order;
``hint_x``, ``hint_y``, ``has_hint``, ``has_hint_y``
    the hints (rows of zeros where a step had none).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from formulations.qp import Block, Layout, QPUpdate, SparseQP, WarmStart
from qpbench import __version__
from qpbench.errors import TraceError
from qpbench.measure.trace_check import KEYS, check_trace
from qpbench.results.files import atomic_write
from qpbench.results.readers import Unreadable, one_line, read_npz, why
from qpbench.results.schema import SchemaError
from qpbench.untrusted import shown

FORMAT = "qpbench-trace"
VERSION = 1


class TraceRecorder:
    """Keeps every update and hint a controller hands its backend (before the clock starts)."""

    def __init__(self, qp: SparseQP, step_cost: float | None = None) -> None:
        self.qp, self.step_cost = qp, step_cost
        self.updates: list[QPUpdate] = []
        self.hints: list[WarmStart | None] = []
        self._first = (qp.P.copy(), qp.A.copy())

    def record(self, update: QPUpdate, hint: WarmStart | None) -> None:
        """Keep copies of one step's update and hint.

        A trace keeps the sparse problem's updates, whose ``P`` never changes (its one ``P``
        is the first step's): an update carrying ``P_values`` (a form's) is refused.
        """
        if update.P_values is not None:
            raise TraceError("a trace records the sparse QP's updates, whose P is constant; "
                             "this update changes P (a form's, not the sparse problem's)")
        self.updates.append(update.copy())
        self.hints.append(None if hint is None else WarmStart(
            hint.x.copy(), None if hint.y is None else hint.y.copy()))

    def save(self, path: Path, case: dict[str, Any]) -> None:
        """Write the recorded sequence as a trace file."""
        if not self.updates:
            raise TraceError("nothing to record: the case solved no QP")
        meta = {"case": case, "step_cost": self.step_cost}
        atomic_write(path, _encode(self.qp, self._first[0], self._first[1], self.updates,
                                   self.hints, meta))


def _changing(rows: np.ndarray) -> np.ndarray:
    """Columns of ``rows`` (steps x entries) that take more than one value."""
    same = (rows == rows[0]) | (np.isnan(rows) & np.isnan(rows[0]))
    return np.flatnonzero(~same.all(axis=0))


def _encode(
    qp: SparseQP, P: sp.csc_matrix, A: sp.csc_matrix, updates: list[QPUpdate],
    hints: list[WarmStart | None], about: dict[str, Any],
) -> bytes:
    n, m, steps = qp.n, qp.m, len(updates)
    arrays: dict[str, np.ndarray] = {
        "P_indptr": P.indptr, "P_indices": P.indices, "P_data": P.data,
        "A_indptr": A.indptr, "A_indices": A.indices, "A_changing": qp.A_changing,
        "A_vals": np.stack([u.A_values for u in updates]),
    }
    A_data = A.data.copy()
    A_data[qp.A_changing] = updates[0].A_values
    arrays["A_data"] = A_data
    for name in ("q", "l", "u"):
        rows = np.stack([getattr(u, name) for u in updates])
        cols = _changing(rows)
        arrays[f"{name}0"], arrays[f"{name}_cols"], arrays[f"{name}_vals"] = rows[0], cols, \
            rows[:, cols]
    arrays["has_hint"] = np.array([h is not None for h in hints])
    arrays["has_hint_y"] = np.array([h is not None and h.y is not None for h in hints])
    arrays["hint_x"] = np.stack([np.zeros(n) if h is None else h.x for h in hints])
    arrays["hint_y"] = np.stack([np.zeros(m) if h is None or h.y is None else h.y
                                 for h in hints])
    meta = {
        "format": FORMAT, "version": VERSION, "qpbench_version": __version__, **about,
        "n": n, "m": m, "steps": steps,
        "layout": {kind: [[b.name, b.start, b.steps, b.width, b.kind] for b in blocks.values()]
                   for kind, blocks in (("variables", qp.layout.variables),
                                        ("rows", qp.layout.rows))},
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


@dataclass(frozen=True)
class Trace:
    """A loaded trace: the pattern, the per-step values and hints."""

    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.meta["steps"])

    @property
    def case(self) -> dict[str, Any]:
        """The case the trace was recorded from."""
        return dict(self.meta["case"])

    @property
    def step_cost(self) -> float | None:
        """What one step of lap time is worth in the QPs' objective (None: no such unit)."""
        value = self.meta.get("step_cost")
        return None if value is None else float(value)

    def qp(self) -> SparseQP:
        """A fresh QP with the trace's pattern and its first step's values."""
        a, n, m = self.arrays, self.meta["n"], self.meta["m"]
        layout = Layout(*(
            {name: Block(name, start, steps, width, kind)
             for name, start, steps, width, kind in self.meta["layout"][key]}
            for key in ("variables", "rows")
        ))
        P = sp.csc_matrix((a["P_data"].copy(), a["P_indices"], a["P_indptr"]), shape=(n, n))
        A = sp.csc_matrix((a["A_data"].copy(), a["A_indices"], a["A_indptr"]), shape=(m, n))
        return SparseQP(P, a["q0"].copy(), A, a["l0"].copy(), a["u0"].copy(), layout,
                        a["A_changing"].copy())

    def update(self, k: int) -> QPUpdate:
        """The values of step ``k``."""
        a = self.arrays
        vectors = []
        for name in ("q", "l", "u"):
            v = a[f"{name}0"].copy()
            v[a[f"{name}_cols"]] = a[f"{name}_vals"][k]
            vectors.append(v)
        q, l, u = vectors
        return QPUpdate(q, l, u, a["A_vals"][k].copy())

    def hint(self, k: int) -> WarmStart | None:
        """The hint the solver was given at step ``k``."""
        a = self.arrays
        if not a["has_hint"][k]:
            return None
        return WarmStart(a["hint_x"][k].copy(),
                         a["hint_y"][k].copy() if a["has_hint_y"][k] else None)


def load_trace(path: Path) -> Trace:
    """Read and check a trace file.

    Every array's type, shape and values are checked (:mod:`qpbench.measure.trace_check`),
    so that a damaged or forged trace is one :class:`~qpbench.errors.TraceError` naming
    the file, never a failure later on.
    """
    try:
        arrays = read_npz(path)
    except FileNotFoundError:
        raise TraceError(f"no such trace file: {shown(path)}") from None
    except (OSError, Unreadable) as exc:
        raise TraceError(f"{shown(path)} is not a readable trace file ({why(exc)})") from exc
    meta = _meta(arrays.pop("meta", None), path)
    missing = [key for key in KEYS if key not in arrays]
    if missing:
        raise TraceError(f"trace {shown(path)} lacks {', '.join(missing)}")
    steps = meta.get("steps")
    if not isinstance(steps, int) or steps < 1 or len(arrays["A_vals"]) != steps:
        raise TraceError(f"trace {shown(path)} is truncated: its step count does not match "
                         "its data")
    try:
        check_trace(meta, arrays)
    except SchemaError as exc:
        raise TraceError(f"trace {shown(path)} is damaged: {exc}") from exc
    trace = Trace(meta, arrays)
    _check_split(trace, path)
    return trace



def _meta(stored: np.ndarray | None, path: Path) -> dict[str, Any]:
    """The trace's metadata: a JSON object in a text array, of this format and version."""
    if stored is None or stored.dtype.kind != "U" or stored.ndim != 0:
        raise TraceError(f"{shown(path)} is not a qpbench trace (no metadata)")
    try:
        meta = json.loads(str(stored), parse_constant=_no_constant)
    except (ValueError, RecursionError):  # not JSON, NaN, an integer of too many digits
        raise TraceError(f"{shown(path)} is not a qpbench trace (its metadata is not JSON)") \
            from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise TraceError(f"{shown(path)} is not a qpbench trace")
    if meta.get("version") != VERSION:
        version = repr(meta.get("version"))[:20]
        raise TraceError(f"trace {shown(path)} has format version {version}; "
                         f"this qpbench reads version {VERSION}")
    return meta


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} in a trace's metadata")


def _check_split(trace: Trace, path: Path) -> None:
    """The row kinds hold: each ``bounds`` row one fixed identity entry (as backends read it)."""
    from formulations.split import Split

    qp = trace.qp()
    try:
        split = Split(qp)
    except ValueError as exc:  # Split states the rule a layout's row kinds break
        raise TraceError(f"trace {shown(path)} is damaged: {exc}") from exc
    fixed = np.isin(qp.A.indices, split.box_rows)
    if fixed[trace.arrays["A_changing"]].any():
        raise TraceError(f"trace {shown(path)} is damaged: it changes entries of 'bounds' rows")


def export_qp(trace: Trace, step: int, path: Path) -> None:
    """Write QP ``step`` of ``trace`` in qpsolvers' form as a sparse ``.npz`` (no pickle).

    Keys: the vectors ``q``, ``h``, ``b``, ``lb``, ``ub``, and for each matrix ``M`` of
    ``P`` (both triangles), ``G`` and ``A`` its CSC arrays ``M_data``, ``M_indices``,
    ``M_indptr`` and ``M_shape``. :func:`load_qp` reads it back as a ``qpsolvers.Problem``.
    """
    from formulations.split import Split, to_qpsolvers

    if not 0 <= step < len(trace):
        raise TraceError(f"step {step} is outside the trace's 0 ... {len(trace) - 1}")
    qp = trace.qp()
    qp.apply(trace.update(step))
    problem, _, _ = to_qpsolvers(Split(qp), qp)
    arrays: dict[str, np.ndarray] = {}
    for name in ("P", "G", "A"):
        matrix = getattr(problem, name).tocsc()
        arrays.update({f"{name}_data": matrix.data, f"{name}_indices": matrix.indices,
                       f"{name}_indptr": matrix.indptr, f"{name}_shape": np.array(matrix.shape)})
    for name in ("q", "h", "b", "lb", "ub"):
        arrays[name] = getattr(problem, name)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    atomic_write(path, buf.getvalue())


def load_qp(path: Path) -> Any:
    """Read a file written by :func:`export_qp` as a ``qpsolvers.Problem``, checked.

    Every matrix must be a valid CSC matrix of ``n`` columns (``P`` square) and every
    vector of the length its matrix gives, else a :class:`~qpbench.errors.TraceError`.
    """
    import qpsolvers

    try:
        a = read_npz(path)
    except (OSError, Unreadable) as exc:
        raise TraceError(f"{shown(path)} is not an exported QP ({why(exc)})") from exc
    missing = [k for k in (*_QP_VECTORS, *(f"{m}_{p}" for m in "PGA" for p in _CSC)) if k not in a]
    if missing:
        raise TraceError(f"{shown(path)} is not an exported QP (it lacks {', '.join(missing)})")
    P, G, A = (_csc(a, name, path) for name in "PGA")
    n = P.shape[1]
    sizes = {"q": n, "h": G.shape[0], "b": A.shape[0], "lb": n, "ub": n}
    if P.shape[0] != n or G.shape[1] != n or A.shape[1] != n or any(
            a[key].shape != (size,) or a[key].dtype.kind != "f" for key, size in sizes.items()):
        raise TraceError(f"{shown(path)} is not an exported QP (its shapes do not fit together)")
    return qpsolvers.Problem(P, a["q"], G, a["h"], A, a["b"], a["lb"], a["ub"])


_QP_VECTORS = ("q", "h", "b", "lb", "ub")
_CSC = ("data", "indices", "indptr", "shape")


def _csc(a: dict[str, np.ndarray], name: str, path: Path) -> sp.csc_matrix:
    """The CSC matrix ``name`` of an exported QP, its pattern checked in full."""
    shape = a[f"{name}_shape"]
    try:
        if shape.shape != (2,) or shape.dtype.kind not in "iu" or a[f"{name}_data"].dtype.kind \
                != "f":
            raise ValueError("a shape of two whole numbers and float values are needed")
        matrix = sp.csc_matrix((a[f"{name}_data"], a[f"{name}_indices"], a[f"{name}_indptr"]),
                               shape=(int(shape[0]), int(shape[1])))
        matrix.check_format(full_check=True)
    except (ValueError, TypeError, OverflowError) as exc:  # scipy's own checks of a pattern
        raise TraceError(f"{shown(path)} is not an exported QP ({name}: {one_line(exc)})") \
            from exc
    return matrix
