"""Cost of the projection p -> (s, e_l, e_n) and of linearising a horizon's tube.

Run as ``python benchmarks/bench_projection.py``. The query points are the positions of
one LQR lap on the paper track, each hinted with the nearest waypoint of the previous
step, as in the closed loop. The baseline is the paper's approach (Appendix B): scan all
waypoints for the nearest one and solve with ``np.linalg.inv`` of its frame, per point.
Every call is timed on its own with ``time.perf_counter_ns``, after a warm-up that is not
recorded, in several rounds, with BLAS/OpenMP pools pinned to one thread and the garbage
collector paused (as ``timeit`` does).
"""

from __future__ import annotations

import argparse
import gc
import platform
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
import scipy
from threadpoolctl import threadpool_limits

import qpbench
from qpbench.control.lqr import LQRController, affine_lqr
from qpbench.results.files import cpu_model
from qpbench.world.drone import POSITION, DroneModel
from qpbench.world.sim import fly_lap
from qpbench.world.track_file import load_track
from qpbench.world.waypoints import Waypoints

HORIZON = 30
TARGET_SINGLE_US = 20.0
TARGET_HORIZON_US = 50.0
WARMUP_CALLS = 200
UNSTABLE_SPREAD = 0.10
"""Spread of the per-round medians above which a result is flagged as unstable."""


class Baseline:
    """The paper's projection: full nearest-waypoint scan, then the inverse frame."""

    def __init__(self, w: Waypoints) -> None:
        self.s, self.p, self.frame, self.bound = w.s, w.p, w.frame, w.bound

    def project(self, point: np.ndarray) -> tuple[float, float, float, int]:
        j = int(np.argmin(np.linalg.norm(self.p - point, axis=1)))
        local = np.linalg.inv(self.frame[j]) @ (point - self.p[j])
        return float(self.s[j] + local[0]), float(local[1]), float(local[2]), j

    def linearise(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        normals, lower, upper = [], [], []
        for point in points:
            j = self.project(point)[3]
            rows = self.frame[j][:, 1:].T
            centre = rows @ self.p[j]
            normals.append(rows)
            lower.append(centre - self.bound)
            upper.append(centre + self.bound)
        return np.array(normals), np.array(lower), np.array(upper)


def lap_queries(w: Waypoints) -> tuple[np.ndarray, np.ndarray]:
    """Positions of one LQR lap and, for each, the nearest waypoint of the step before."""
    model = DroneModel.paper()
    gain = affine_lqr(model, np.eye(10), np.eye(3))
    lap = fly_lap(model, w, LQRController(model, w, gain))
    if not lap.completed:
        sys.exit(f"the LQR lap did not finish: {lap.reason}")
    points = np.ascontiguousarray(lap.log.x[:, POSITION])
    index = w.project(points).index
    hints = np.concatenate([[0], index[:-1]])
    return points, hints


def time_calls(fn: Callable[..., object], args: Sequence[tuple], rounds: int) -> np.ndarray:
    """Nanoseconds of each call, shape (rounds, len(args)); the warm-up is discarded."""
    for a in args[:WARMUP_CALLS]:
        fn(*a)
    out = np.empty((rounds, len(args)))
    clock = time.perf_counter_ns
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(rounds):
            for i, a in enumerate(args):
                t0 = clock()
                fn(*a)
                out[r, i] = clock() - t0
    finally:
        if gc_was_enabled:
            gc.enable()
    return out


def clock_overhead_ns(n: int = 100_000) -> float:
    clock = time.perf_counter_ns
    samples = np.empty(n)
    for i in range(n):
        t0 = clock()
        samples[i] = clock() - t0
    return float(np.median(samples))


def measure(w: Waypoints, points: np.ndarray, hints: np.ndarray, rounds: int,
            stride: int) -> dict[str, np.ndarray]:
    base = Baseline(w)
    single = [(p, int(h)) for p, h in zip(points, hints)]
    starts = range(1, len(points) - HORIZON, stride)
    # The horizon at step k: the next 30 positions, hinted with the previous step's indices.
    index = w.project(points).index
    horizons = [(points[k + 1 : k + 1 + HORIZON], index[k : k + HORIZON]) for k in starts]
    return {
        "a project_one, hinted": time_calls(w.project_one, single, rounds),
        "b project, k-d tree": time_calls(lambda p: w.project(p), [(p,) for p in points],
                                          rounds),
        "d baseline, one point": time_calls(base.project, [(p,) for p in points], rounds),
        "c linearise 30, hinted": time_calls(w.linearise, horizons, rounds),
        "c linearise 30, no hint": time_calls(lambda p: w.linearise(p),
                                              [(p,) for p, _ in horizons], rounds),
        "d baseline, 30 points": time_calls(base.linearise, [(p,) for p, _ in horizons],
                                            rounds),
    }


def check_agreement(w: Waypoints, points: np.ndarray, hints: np.ndarray) -> str:
    """How far the baseline's answers are from the exact projection, over the lap."""
    base = Baseline(w)
    exact = np.array([w.project_one(p, int(h))[:3] for p, h in zip(points, hints)])
    approx = np.array([base.project(p)[:3] for p in points])
    ds = (approx[:, 0] - exact[:, 0] + w.length / 2) % w.length - w.length / 2
    de = np.abs(approx[:, 1:] - exact[:, 1:]).max(axis=0)
    tree = w.project(points)
    unhinted = np.stack([tree.s, tree.e_l, tree.e_n], axis=1)
    same = bool(np.allclose(unhinted, exact, rtol=0, atol=1e-9))
    return (f"baseline vs exact over the lap: max |ds| {np.abs(ds).max():.2e} m, "
            f"|de_l| {de[0]:.2e} m, |de_n| {de[1]:.2e} m; "
            f"k-d tree path agrees with hinted path: {same}")


def print_table(results: dict[str, np.ndarray]) -> None:
    med = {k: float(np.median(v)) / 1e3 for k, v in results.items()}
    base = {"a": med["d baseline, one point"], "b": med["d baseline, one point"],
            "c": med["d baseline, 30 points"], "d": None}
    header = (f"{'case':<26}{'median us':>11}{'p99 us':>10}{'speed-up':>10}"
              f"{'target us':>11}{'meets':>7}{'rounds spread':>15}")
    print(header)
    print("-" * len(header))
    for name, samples in results.items():
        p99 = float(np.percentile(samples, 99)) / 1e3
        ref = base[name[0]]
        speed = f"{ref / med[name]:.1f}x" if ref else "1.0x"
        horizon = "30" in name
        target = TARGET_HORIZON_US if horizon else TARGET_SINGLE_US
        meets = "-" if name.startswith("d") else ("yes" if med[name] <= target else "NO")
        rounds = np.median(samples, axis=1)
        spread = rounds.max() / rounds.min() - 1
        flag = " !" if spread > UNSTABLE_SPREAD else ""
        print(f"{name:<26}{med[name]:>11.2f}{p99:>10.2f}{speed:>10}{target:>11.0f}{meets:>7}"
              f"{spread:>14.1%}{flag}")
    print("speed-up = baseline median / case median ((a), (b) vs one point; (c) vs 30 points)")
    print(f"targets: at most {TARGET_SINGLE_US:g} us per single projection, "
          f"{TARGET_HORIZON_US:g} us per {HORIZON}-point horizon (median)")
    print(f"'!' marks a case whose per-round medians spread by more than {UNSTABLE_SPREAD:.0%}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds per case")
    parser.add_argument("--stride", type=int, default=4,
                        help="use every n-th lap step as the start of a horizon")
    args = parser.parse_args()
    w = Waypoints(load_track("paper"))
    points, hints = lap_queries(w)
    print(f"machine: {platform.machine()} | processor: {platform.processor() or '-'} | "
          f"cpu: {cpu_model()}")
    print(f"python {platform.python_version()} | numpy {np.__version__} | "
          f"scipy {scipy.__version__} | qpbench {qpbench.__version__}")
    print(f"track 'paper', {w.count} waypoints; {len(points)} query points from one LQR lap; "
          f"{args.rounds} rounds; clock overhead {clock_overhead_ns():.0f} ns per call "
          "(included)")
    with threadpool_limits(limits=1):
        results = measure(w, points, hints, args.rounds, args.stride)
    print()
    print_table(results)
    print()
    print(check_agreement(w, points, hints))


if __name__ == "__main__":
    main()
