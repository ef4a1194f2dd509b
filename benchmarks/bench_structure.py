"""What structure exploitation buys on this project's LMPC QPs: CPU time on the same QPs.

Two comparisons, each on LMPC QPs at states of the LQR lap (its safe set that lap), every
variant solving the same QPs in turn so that the machine's load falls on all alike, timed
by the thread's CPU clock (``time.thread_time_ns``), which a loaded machine's waits for a
core do not inflate:

- PIQP hot: its ``sparse_ldlt`` on the sparse form against the stage-wise form's default,
  ``sparse_multistage``, and ``sparse_ldlt`` there too (the call with the form's work);
- native HPIPM cold (setup and solve) against its partial condensing into ``N2`` blocks.

Run as ``python benchmarks/bench_structure.py [--constraints paper] [--qps 30]
[--horizons 2,5,10,15,20,30]``; it prints the machine's load with the figures.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from threadpoolctl import threadpool_limits

from formulations.qp import QPUpdate
from formulations.stagewise import StagewiseForm
from qpbench.cli.options import positive_int
from qpbench.control.scenario import ConstraintForm, World
from qpbench.solvers import make_backend
from qpbench.solvers.forms import with_form
from qpbench.world.track_file import load_track


def lmpc_steps(world, constraints, count):
    """The LMPC formulation and ``count`` of its steps' updates along the LQR lap."""
    formulation = world.lmpc(constraints)
    lap = world.lqr_lap
    params = world.lmpc_parameters(formulation, lap, constraints)
    qp = formulation.qp
    picked = set(np.linspace(60, lap.steps - 60, count).astype(int).tolist())
    updates = []
    for step in range(max(picked) + 1):
        params.write(lap.log.x[step], None)
        if step in picked:
            updates.append(QPUpdate(qp.q.copy(), qp.l.copy(), qp.u.copy(),
                                    qp.A.data[qp.A_changing].copy()))
    return formulation, updates


def timed_round(backends, formulation, updates, repeats):
    """Each backend's CPU times and iterations over the updates, the backends in turn."""
    cpu = {name: [] for name in backends}
    iterations = {name: [] for name in backends}
    for update in updates:
        formulation.qp.apply(update)
        for _ in range(repeats):
            for name, backend in backends.items():
                t0 = time.thread_time_ns()
                result = backend.solve(update, None)
                cpu[name].append((time.thread_time_ns() - t0) / 1e6)
                iterations[name].append(max(result.iterations, 1))
    return cpu, iterations


def show(title, cpu, iterations):
    print(title)
    for name in cpu:
        c, it = np.array(cpu[name]), np.array(iterations[name])
        print(f"  {name:34s} median {np.median(c):6.2f} ms  p90 {np.percentile(c, 90):6.2f}  "
              f"iterations median {np.median(it):3.0f}  per iteration {np.median(c / it):.3f} ms")


def piqp(formulation, updates):
    form = StagewiseForm(formulation.qp)
    backends = {
        "sparse form, sparse_ldlt": make_backend("piqp", formulation.qp, mode="hot"),
        "stage-wise form, sparse_multistage": with_form(
            make_backend("piqp", form.qp, mode="hot", form="stagewise"), form),
        "stage-wise form, sparse_ldlt": with_form(
            make_backend("piqp", form.qp, mode="hot", form="stagewise",
                         settings={"kkt_solver": "sparse_ldlt"}), form),
    }
    timed_round(backends, formulation, updates[:1], 1)  # first setups, kept apart
    return timed_round(backends, formulation, updates, 2)


def hpipm(formulation, updates, horizons):
    form = StagewiseForm(formulation.qp)
    backends = {}
    for n2 in [0, *horizons]:
        settings = {"cond_horizon": n2} if n2 else {}
        name = f"N2 = {n2}" if n2 else "no condensing"
        backend = with_form(make_backend("hpipm", form.qp, mode="cold", form="stagewise",
                                         settings=settings), form)
        backends[name] = backend
    return timed_round(backends, formulation, updates, 2)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--constraints", default="paper")
    parser.add_argument("--qps", type=positive_int, default=30)
    parser.add_argument("--horizons", default="2,5,10,15,20,30")
    args = parser.parse_args()
    constraints = ConstraintForm.named(args.constraints)
    horizons = [int(h) for h in args.horizons.split(",")]
    world = World(load_track("paper"))
    formulation, updates = lmpc_steps(world, constraints, args.qps)
    load = os.getloadavg()[0]
    with threadpool_limits(1):
        show(f"PIQP, hot, {len(updates)} LMPC QPs ({args.constraints} form) twice each, CPU "
             "time of the call with the form's work", *piqp(formulation, updates))
        show("native HPIPM, cold (setup and solve), the same QPs twice each, CPU time",
             *hpipm(formulation, updates, horizons))
    print(f"load average {load:.1f} before, {os.getloadavg()[0]:.1f} after, "
          f"{os.cpu_count()} cores")


if __name__ == "__main__":
    main()
