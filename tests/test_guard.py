"""The guard process: the same solves as in-process, and a hang or crash costs one solve."""

import os
import signal
import time

import numpy as np
import pytest
from conftest import abort_quietly
from proctree import alive, descendants, kill_tree, linux_only, socket_held, wait_for
from test_condensed_varying import small_steps
from test_stage_dynamics import FULL, build

from qpbench.control.receding import RecedingController
from qpbench.control.scenario import ConstraintForm, World
from qpbench.solvers import Status, backend_class, guard, make_backend
from qpbench.solvers.forms import build_form, with_form
from qpbench.solvers.guard import GuardedBackend
from qpbench.world.track_file import load_track

PIQP = backend_class("piqp")
LIMIT_S = 5.0
"""Far above a solve of these small sequences (milliseconds)."""


@pytest.fixture(scope="module")
def world():
    return World(load_track("loop"))


def lmpc(world):
    form = ConstraintForm.named("safe")
    return world.lmpc_parameters(world.lmpc(form), world.lqr_lap, form)


def fly(world, backend_of, steps):
    """The inputs and solve records of ``steps`` closed-loop LMPC steps."""
    params = lmpc(world)
    backend = backend_of(params.formulation.qp)
    controller = RecedingController(params, backend)
    x, inputs = world.lqr_lap.log.x[0], []
    for _ in range(steps):
        inputs.append(controller.control(x))
        x = world.model.step(x, inputs[-1])
    backend.close()
    return np.array(inputs), [r._asdict() for r in controller.records]


def misbehaving(fault, at):
    """PIQP whose ``at``-th solve in each process misbehaves (a guard process counts afresh)."""
    class Misbehaving(PIQP):
        def _solve(self):
            self.calls = getattr(self, "calls", 0) + 1
            if self.calls == at:
                fault()
            return super()._solve()

    return Misbehaving


@pytest.mark.parametrize("mode", ["cold", "hot"])
def test_guarded_solves_are_the_solves_in_process(world, mode):
    plain, plain_rows = fly(world, lambda qp: make_backend("piqp", qp, mode=mode), 20)
    guarded, rows = fly(
        world, lambda qp: GuardedBackend(make_backend("piqp", qp, mode=mode), LIMIT_S), 20)
    np.testing.assert_array_equal(guarded, plain)
    assert [r["iterations"] for r in rows] == [r["iterations"] for r in plain_rows]
    assert all(r["ok"] for r in rows)
    # the child times the call; the round trip is counted as the harness's time
    assert all(0 < r["solve_ns"] <= r["call_ns"] for r in rows)
    assert all(r["overhead_ns"] > 0 for r in rows)
    if mode == "hot":  # one workspace in one child: a setup once, updates after
        assert rows[0]["setup_ns"] > 0 and all(r["setup_ns"] == 0 for r in rows[1:])


def test_a_changing_P_reaches_the_child():
    """Hot PIQP on the condensed form of time-varying MPC stages: guarded, the same answers.

    The form's update carries its P at every step; a child that missed it would solve the
    first step's P again.
    """
    answers = []
    for guarded in (False, True):
        f = build("mpc", "quadratic", "quadratic", False, FULL)
        form = build_form("condensed", f.qp)
        assert form.qp.P_changes
        native = make_backend("piqp", form.qp, mode="hot", form="condensed")
        backend = with_form(GuardedBackend(native, LIMIT_S) if guarded else native, form)
        answers.append([backend.solve(update, None).x for update in small_steps(f, 11)])
        backend.close()
    np.testing.assert_array_equal(answers[1], answers[0])


@pytest.mark.parametrize(("fault", "status", "message"), [
    (lambda: time.sleep(600), Status.TIME_LIMIT, "no answer within 0.5 s"),
    (abort_quietly, Status.ERROR, "the solver's process died (signal SIGABRT)"),
    (lambda: os._exit(3), Status.ERROR, "the solver's process died (exit code 3)"),
])
def test_a_hung_or_dead_solve_costs_one_step_and_the_next_starts_afresh(
        world, fault, status, message):
    cls = misbehaving(fault, at=3)
    _, rows = fly(world, lambda qp: GuardedBackend(cls(qp, mode="hot"), 0.5), 5)
    assert [r["ok"] for r in rows] == [True, True, False, True, True]
    assert rows[2]["status"] == status.value and message in rows[2]["reason"]
    assert rows[3]["setup_ns"] > 0  # a fresh child: its hot workspace is set up again
    assert all(r["setup_ns"] == 0 for r in rows[4:])


def test_an_exception_in_the_child_is_one_failed_solve(world):
    def fault():
        raise RuntimeError("deliberate")

    _, rows = fly(world, lambda qp: GuardedBackend(misbehaving(fault, at=2)(qp), LIMIT_S), 4)
    assert [r["ok"] for r in rows] == [True, False, True, True]
    assert rows[1]["reason"] == "status error: RuntimeError: deliberate"
    assert rows[2]["setup_ns"] == 0  # the same child goes on


def test_a_memory_error_in_the_child_ends_the_case(world):
    def fault():
        raise MemoryError("deliberately out of memory")

    with pytest.raises(MemoryError, match="deliberately out of memory"):
        fly(world, lambda qp: GuardedBackend(misbehaving(fault, at=2)(qp), LIMIT_S), 3)


def test_close_ends_the_child(world):
    qp = lmpc(world).formulation.qp
    backend = GuardedBackend(make_backend("piqp", qp), LIMIT_S)
    pid, _ = backend._start()
    backend.close()
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # reaped: no such child any more
    backend.close()  # and a second close does nothing


def test_the_guard_reads_like_its_backend(world):
    qp = lmpc(world).formulation.qp
    inner = make_backend("piqp", qp, mode="cold", profile="high")
    guarded = GuardedBackend(inner, LIMIT_S)
    assert (guarded.name, guarded.mode, guarded.qp) == ("piqp", "cold", qp)
    assert guarded.accept_tolerance == inner.accept_tolerance
    assert guarded.takes_hint is inner.takes_hint is False  # cold: no warm start
    with pytest.raises(ValueError, match="limit_s must be positive"):
        GuardedBackend(inner, 0.0)


def _orphaned(watchdog):
    """Fork a parent that forks a child following it; (parent pid, child pid).

    With ``watchdog`` the child is told that ``prctl`` is not there, as off Linux.
    """
    r, w = os.pipe()
    parent = os.fork()
    if parent == 0:
        try:
            os.close(r)
            if watchdog:
                guard._parent_death_signal = lambda: False  # this process's copy only
            me = os.getpid()
            child = os.fork()
            if child == 0:
                guard.die_with_parent(me)
                time.sleep(600)
            else:
                os.write(w, f"{child}\n".encode())
                time.sleep(600)
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r) as pipe:  # both processes keep the writing end: read one line
        return parent, int(pipe.readline())


@linux_only
@pytest.mark.parametrize("watchdog", [False, True], ids=["parent-death-signal", "watchdog"])
def test_a_guard_or_worker_process_ends_when_its_parent_is_killed(watchdog):
    parent, child = _orphaned(watchdog)
    tree = descendants(os.getpid())
    try:
        assert parent in tree and child in tree and alive(child, tree[child])
        os.kill(parent, signal.SIGKILL)
        os.waitpid(parent, 0)
        wait_for(lambda: not alive(child, tree[child]), 30, "the child ended with its parent")
    finally:
        kill_tree(tree)


def test_a_process_whose_parent_is_already_gone_exits_at_once():
    pid = os.fork()
    if pid == 0:
        try:
            guard.die_with_parent(os.getpid())  # not its parent: as if the parent had died
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 1


@linux_only
def test_the_guard_process_holds_none_of_the_parents_end(world):
    backend = GuardedBackend(make_backend("piqp", lmpc(world).formulation.qp), LIMIT_S)
    pid, ours = backend._start()
    try:
        inode = os.fstat(ours.fileno()).st_ino
        wait_for(lambda: not socket_held(pid, inode), 30, "the guard closed the parent's end")
        assert socket_held(os.getpid(), inode)  # the check sees what it looks for
    finally:
        backend.close()
