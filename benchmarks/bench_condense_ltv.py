"""The condensed form's work per step, with the stages' dynamics constant or time-varying.

On the paper's sizes (N = 30, 10 states, 3 inputs, the paper track) each of MPC and LMPC in
both constraint forms is posed twice: on the paper's affine model at every stage (the
constant condensed form, built once) and on the nonlinear plant's equations linearised
along the LQR lap at every step (the condensed form of time-varying stages, condensed anew
at every step, its ``P`` too where the states carry cost: MPC). Each step writes the
sparse QP along the LQR lap (the stages first, for the varying one), then times
``form.update`` and ``form.expand`` (with multipliers) of a fixed answer, and where ``P``
changes its hand-over to a dense backend (``DenseParts.refresh_P``: the symmetric ``P``
from the step's upper triangle, part of the backend's update); the sparse writes are not
timed. Reported: median, p99 and max per step, in microseconds. Run as
``python benchmarks/bench_condense_ltv.py [--steps 300] [--repeats 3]``; it says the
machine's load average before and after, since the figures mean little on a busy machine.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from threadpoolctl import threadpool_limits

from formulations.condensed import CondensedForm
from formulations.condensed_varying import VaryingCondensedForm
from formulations.horizon import Horizon, StagePattern
from formulations.lmpc import LMPCFormulation
from formulations.mpc import MPCFormulation
from qpbench.control.scenario import Q_MU_MPC, ConstraintForm, World
from qpbench.solvers.forms import DenseParts
from qpbench.world.plant import NonlinearPlant
from qpbench.world.track_file import load_track


def formulation(world: World, controller: str, form: ConstraintForm, varying: bool):
    """World's MPC or LMPC, its horizon on the plant's Jacobian pattern when ``varying``."""
    pattern = None
    if varying:
        A, B = NonlinearPlant(world.model).jacobian_pattern()
        pattern = StagePattern(A, B)
    slack = form.mpc_slack if controller == "mpc" else form.lmpc_slack
    horizon = Horizon(world.affine, world.N, world.boxes, slack, pattern)
    if controller == "mpc":
        eye = np.eye(world.affine.nx)
        return MPCFormulation(horizon, eye, np.eye(world.affine.nu), world.model.hover_input,
                              world.gain.P, Q_MU_MPC * eye)
    return LMPCFormulation(horizon, world.K, form.lmpc_terminal, form.cost_unit,
                           form.relative_cost)


def parameters(world: World, f, controller: str, form: ConstraintForm):
    if controller == "mpc":
        return world.mpc_parameters(f, form)
    return world.lmpc_parameters(f, world.lqr_lap, form)


def measure(world: World, controller: str, form: ConstraintForm, varying: bool, steps: int,
            repeats: int) -> dict[str, np.ndarray]:
    """Per-step times (ns) of the form's update and expansion along the LQR lap."""
    f = formulation(world, controller, form, varying)
    params = parameters(world, f, controller, form)
    plant = NonlinearPlant(world.model)
    log, N = world.lqr_lap.log, world.N
    steps = min(steps, len(log.u) - N)
    build = VaryingCondensedForm if varying else CondensedForm
    form_of = build(f.qp)
    answer = np.random.default_rng(0).normal(size=form_of.qp.n)
    duals = np.random.default_rng(1).normal(size=form_of.qp.m)
    parts = DenseParts(form_of.qp)
    times: dict[str, list[int]] = {"update": [], "expand": []}
    if form_of.qp.P_changes:
        times["P hand"] = []
    for repeat in range(repeats + 1):  # the first pass warms up (compilation, caches)
        params.reset()
        for t in range(steps):
            if varying:
                f.write_stages(*plant.linearise(log.x[t:t + N], log.u[t:t + N]))
            update, _ = params.write(log.x[t], None)
            t0 = time.perf_counter_ns()
            form_of.update(update)
            t1 = time.perf_counter_ns()
            form_of.expand(answer, duals)
            t2 = time.perf_counter_ns()
            if form_of.qp.P_changes:
                parts.refresh_P(form_of.qp)
            t3 = time.perf_counter_ns()
            if repeat:
                times["update"].append(t1 - t0)
                times["expand"].append(t2 - t1)
                if form_of.qp.P_changes:
                    times["P hand"].append(t3 - t2)
    return {k: np.array(v) for k, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    world = World(load_track("paper"))
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{'case':<24}{'stages':<10}{'P':<10}{'part':<8}{'median us':>10}{'p99 us':>10}"
          f"{'max us':>10}")
    with threadpool_limits(1):
        for controller in ("mpc", "lmpc"):
            for name in ("paper", "safe"):
                form = ConstraintForm.named(name)
                for varying in (False, True):
                    times = measure(world, controller, form, varying, args.steps, args.repeats)
                    P = "changes" if "P hand" in times else "constant"
                    for part, ns in times.items():
                        us = ns / 1e3
                        print(f"{controller + '/' + name:<24}"
                              f"{'varying' if varying else 'constant':<10}{P:<10}{part:<8}"
                              f"{np.median(us):>10.1f}{np.percentile(us, 99):>10.1f}"
                              f"{us.max():>10.1f}")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
