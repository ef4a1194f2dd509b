"""What qpbench's hot path adds to each native solver, against a bare loop over its own API.

Both loops solve the same recorded QP sequence with the same settings and the same starting
points, one persistent workspace each:

``ours``
    ``backend.solve(update, hint)`` in ``hot`` mode, timed around the call, as the closed
    loop times it; it converts the canonical update to the solver's form itself.
``bare``
    the solver's own update and solve calls, with the data already in the solver's form
    (converted before the clock), as a hand-written MPC loop would make them.

The difference is what the backend layer costs on top of the solver. Loops alternate
(ours, bare, bare, ours, ...) so both see the same machine; each QP keeps its fastest
time over the repeats. Iteration counts are compared too: the two loops must do the same
work, or the timing comparison means nothing. Target: at most 20 us added per solve, or
20 % of the bare median, whichever is larger. Run as::

    qpbench --solvers piqp --controllers lmpc --laps 1 --record lmpc.npz --no-replay
    python benchmarks/bench_hotpath.py lmpc.npz [--solvers osqp,piqp] [--steps 400]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from formulations.split import RowStack, Split
from qpbench.measure.trace import Trace, load_trace
from qpbench.solvers import make_backend

TARGET_US, TARGET_RATIO = 20.0, 0.20


def ours(trace: Trace, solver: str, steps: int) -> Callable[[], tuple[np.ndarray, np.ndarray]]:
    """The backend's hot path, as the harness calls it."""
    updates = [trace.update(k) for k in range(steps)]
    hints = [trace.hint(k) for k in range(steps)]

    def run() -> tuple[np.ndarray, np.ndarray]:
        backend = make_backend(solver, trace.qp(), mode="hot")
        times, iters = np.empty(steps), np.empty(steps, dtype=int)
        for k in range(steps):
            backend.qp.apply(updates[k])  # the formulation's write, outside the call
            t0 = time.perf_counter_ns()
            result = backend.solve(updates[k], hints[k])
            times[k] = time.perf_counter_ns() - t0
            iters[k] = result.iterations
        return times, iters

    return run


def _sequence(trace: Trace, steps: int) -> list[Any]:
    """Each step's QP, in canonical form, ready for a bare loop to convert untimed."""
    qps = []
    for k in range(steps):
        qp = trace.qp()
        qp.apply(trace.update(k))
        qps.append(qp)
    return qps


def bare_osqp(trace: Trace, steps: int, settings: dict[str, Any]) -> Callable:
    import osqp

    qps, changing = _sequence(trace, steps), trace.qp().A_changing
    data = [(qp.q, qp.l, qp.u, qp.A.data[changing].copy()) for qp in qps]
    hints = [trace.hint(k) for k in range(steps)]

    def run() -> tuple[np.ndarray, np.ndarray]:
        solver, first = osqp.OSQP(), qps[0]
        # OSQP keeps the arrays it is set up with and its update writes into them
        solver.setup(first.P.copy(), first.q.copy(), first.A.copy(), first.l.copy(),
                     first.u.copy(), **settings)
        times, iters = np.empty(steps), np.empty(steps, dtype=int)
        for k, (q, l, u, ax) in enumerate(data):
            hint = hints[k]
            t0 = time.perf_counter_ns()
            if k:
                solver.update(q=q, l=l, u=u, Ax=ax, Ax_idx=changing)
            if hint is not None:
                if hint.y is not None:
                    solver.warm_start(x=hint.x, y=hint.y)
                else:
                    solver.warm_start(x=hint.x)
            result = solver.solve(raise_error=False)
            times[k] = time.perf_counter_ns() - t0
            iters[k] = result.info.iter
        return times, iters

    return run


def bare_piqp(trace: Trace, steps: int, settings: dict[str, Any]) -> Callable:
    import piqp

    qps = _sequence(trace, steps)
    split = Split(qps[0])
    parts = [split.split(qp) for qp in qps]

    def run() -> tuple[np.ndarray, np.ndarray]:
        solver, s = piqp.SparseSolver(), parts[0]
        for key, value in settings.items():
            setattr(solver.settings, key, value)
        solver.setup(s.P, s.q, s.A_eq, s.b, s.G, s.h_l, s.h_u, s.x_l, s.x_u)
        times, iters = np.empty(steps), np.empty(steps, dtype=int)
        for k, s in enumerate(parts):
            t0 = time.perf_counter_ns()
            if k:
                solver.update(c=s.q, A=s.A_eq, b=s.b, G=s.G, h_l=s.h_l, h_u=s.h_u,
                              x_l=s.x_l, x_u=s.x_u)
            solver.solve()
            times[k] = time.perf_counter_ns() - t0
            iters[k] = solver.result.info.iter
        return times, iters

    return run


def bare_clarabel(trace: Trace, steps: int, settings: dict[str, Any]) -> Callable:
    import clarabel

    qps = _sequence(trace, steps)
    first = qps[0]
    eq = first.layout.rows_of_kind("equality")
    rest = np.setdiff1d(np.arange(first.m), eq)
    up, lo = rest[np.isfinite(first.u[rest])], rest[np.isfinite(first.l[rest])]
    stack = RowStack(first.A, [(eq, 1.0), (up, 1.0), (lo, -1.0)])
    data = []
    for qp in qps:
        stack.refresh(qp.A.data)
        b = np.concatenate([qp.l[eq], qp.u[up], -qp.l[lo]])
        data.append((qp.q, b, stack.matrix.data.copy()))
    matrix = stack.matrix.copy()
    cones = [clarabel.ZeroConeT(eq.size), clarabel.NonnegativeConeT(up.size + lo.size)]

    def run() -> tuple[np.ndarray, np.ndarray]:
        options = clarabel.DefaultSettings()
        for key, value in settings.items():
            setattr(options, key, value)
        q, b, a = data[0]
        matrix.data[:] = a
        solver = clarabel.DefaultSolver(first.P, q, matrix, b, cones, options)
        times, iters = np.empty(steps), np.empty(steps, dtype=int)
        for k, (q, b, a) in enumerate(data):
            t0 = time.perf_counter_ns()
            if k:
                solver.update(q=q, b=b, A=a)
            solution = solver.solve()
            times[k] = time.perf_counter_ns() - t0
            iters[k] = solution.iterations
        return times, iters

    return run


def bare_proxsuite(trace: Trace, steps: int, settings: dict[str, Any]) -> Callable:
    import proxsuite

    proxqp = proxsuite.proxqp
    qps = _sequence(trace, steps)
    first = qps[0]
    eq = first.layout.rows_of_kind("equality")
    rest = np.setdiff1d(np.arange(first.m), eq)
    A, C = RowStack(first.A, [(eq, 1.0)]), RowStack(first.A, [(rest, 1.0)])
    data = []
    for qp in qps:
        A.refresh(qp.A.data)
        C.refresh(qp.A.data)
        data.append((qp.q, A.matrix.copy(), qp.l[eq], C.matrix.copy(), qp.l[rest], qp.u[rest]))

    guess, hint = proxqp.InitialGuess, trace.hint(0)
    first_hint = None
    if hint is not None:
        y = None if hint.y is None else hint.y[eq]
        z = None if hint.y is None else hint.y[rest]
        first_hint = (hint.x, y, z)

    def run() -> tuple[np.ndarray, np.ndarray]:
        solver = proxqp.sparse.QP(first.n, eq.size, rest.size)
        for key, value in settings.items():
            setattr(solver.settings, key, value)
        solver.init(first.P, *data[0])
        times, iters = np.empty(steps), np.empty(steps, dtype=int)
        for k, (g, a, b, c, l, u) in enumerate(data):
            t0 = time.perf_counter_ns()
            if k:
                solver.update(g=g, A=a, b=b, C=c, l=l, u=u,
                              update_preconditioner=solver.settings.update_preconditioner)
                solver.settings.initial_guess = guess.WARM_START_WITH_PREVIOUS_RESULT
                solver.solve()
            elif first_hint is not None:  # as the backend: the hint starts the first solve
                solver.settings.initial_guess = guess.WARM_START
                solver.solve(*first_hint)
            else:
                solver.solve()
            times[k] = time.perf_counter_ns() - t0
            iters[k] = solver.results.info.iter
        return times, iters

    return run


BARE = {"osqp": bare_osqp, "piqp": bare_piqp, "clarabel": bare_clarabel,
        "proxsuite": bare_proxsuite}


def compare(trace: Trace, solver: str, steps: int, repeats: int) -> dict[str, Any]:
    """Time both loops, alternating, and keep each QP's fastest time per loop."""
    settings = make_backend(solver, trace.qp(), mode="hot").solver_settings
    loops = {"ours": ours(trace, solver, steps), "bare": BARE[solver](trace, steps, settings)}
    best = {name: np.full(steps, np.inf) for name in loops}
    iters: dict[str, np.ndarray] = {}
    for r in range(repeats):
        for name in (("ours", "bare") if r % 2 == 0 else ("bare", "ours")):
            times, its = loops[name]()
            best[name] = np.minimum(best[name], times)
            if name in iters and not np.array_equal(iters[name], its):
                raise SystemExit(f"{solver} {name}: iterations differ between repeats")
            iters[name] = its
    later = slice(1, None)  # the first solve (set-up) is kept apart
    ours_us, bare_us = best["ours"][later] / 1e3, best["bare"][later] / 1e3
    added = ours_us - bare_us
    bare_median = float(np.median(bare_us))
    return {
        "solver": solver,
        "qps": steps - 1,
        "same_iterations": bool(np.array_equal(iters["ours"], iters["bare"])),
        "bare_median_us": bare_median,
        "ours_median_us": float(np.median(ours_us)),
        "added_median_us": float(np.median(added)),
        "added_p90_us": float(np.percentile(added, 90)),
        "ratio": float(np.median(ours_us) / bare_median),
        "allowed_us": max(TARGET_US, TARGET_RATIO * bare_median),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("trace", type=Path, help="a trace written by 'qpbench run --record'")
    parser.add_argument("--solvers", default="osqp,clarabel,piqp,proxsuite")
    parser.add_argument("--steps", type=int, default=400, help="QPs from the trace's start")
    parser.add_argument("--repeats", type=int, default=4)
    args = parser.parse_args()
    trace = load_trace(args.trace)
    steps = min(args.steps, len(trace))
    case = trace.case
    print(f"trace {args.trace}: {case.get('controller')} {case.get('constraints')}, "
          f"first {steps} of {len(trace)} QPs, {args.repeats} repeats, best time per QP")
    print(f"{'solver':10} {'bare us':>9} {'ours us':>9} {'added':>8} {'p90':>8} "
          f"{'ratio':>6} {'allowed':>8}  same iters  verdict")
    with threadpool_limits(1):
        for solver in args.solvers.split(","):
            r = compare(trace, solver, steps, args.repeats)
            verdict = "ok" if r["added_median_us"] <= r["allowed_us"] else "over"
            print(f"{solver:10} {r['bare_median_us']:9.1f} {r['ours_median_us']:9.1f} "
                  f"{r['added_median_us']:8.1f} {r['added_p90_us']:8.1f} {r['ratio']:6.3f} "
                  f"{r['allowed_us']:8.1f}  {str(r['same_iterations']):10}  {verdict}")


if __name__ == "__main__":
    main()
