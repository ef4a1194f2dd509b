"""One solver over a recorded QP sequence, each solve timed, under one wall-clock cap.

Where ``qpbench replay`` would wait for a solve that takes minutes, this says which QPs
take how long, and stops at the cap: the solves run in a child process, in order from the
first QP (a hot solver's state depends on every QP before), and those from ``--first`` on
are reported. Run as
``python benchmarks/replay_probe.py TRACE --solver proxsuite [--first 0] [--last 320]
[--cap 900]``; record the trace with
``qpbench --solvers piqp --controllers lmpc --laps 1 --constraints paper --record TRACE``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import queue
import time
from pathlib import Path

from qpbench.cli.options import positive_float, positive_int
from qpbench.measure.trace import load_trace
from qpbench.solvers import make_backend


def solve_all(path: Path, solver: str, last: int, out: mp.Queue) -> None:
    """In the child: solve QPs 0 to ``last`` hot, sending ``(k, s, status, iterations)``."""
    trace = load_trace(path)
    backend = make_backend(solver, trace.qp(), mode="hot")
    for k in range(min(last + 1, len(trace))):
        t0 = time.perf_counter()
        result = backend.solve(trace.update(k), None)
        out.put((k, time.perf_counter() - t0, str(result.status), result.iterations))
    out.put(None)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("trace", type=Path)
    parser.add_argument("--solver", default="proxsuite")
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--last", type=positive_int, default=320)
    parser.add_argument("--cap", type=positive_float, default=900.0, help="seconds in all")
    args = parser.parse_args()
    results: mp.Queue = mp.Queue()
    child = mp.Process(target=solve_all, args=(args.trace, args.solver, args.last, results))
    child.start()
    deadline, rows, done = time.monotonic() + args.cap, [], False
    while not done and time.monotonic() < deadline:
        try:
            row = results.get(timeout=1.0)
        except queue.Empty:
            done = not child.is_alive() and results.empty()
            continue
        done = row is None
        if row is not None:
            rows.append(row)
    if done:
        child.join()
    else:
        child.kill()
        print(f"stopped at the cap of {args.cap:g} s: QP {rows[-1][0] + 1 if rows else 0} "
              "had not returned")
    rows = [r for r in rows if r[0] >= args.first]
    print(f"{len(rows)} QPs timed, {sum(1 for r in rows if r[1] > 1.0)} of them over 1 s; "
          "the slowest:")
    for k, seconds, status, iterations in sorted(rows, key=lambda r: -r[1])[:12]:
        print(f"  QP {k}: {seconds:.2f} s, {status}, {iterations} iterations")


if __name__ == "__main__":
    main()
