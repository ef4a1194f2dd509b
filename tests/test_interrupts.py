"""Ctrl-C and SIGTERM stop every command, even inside native code that swallows them.

CasADi checks for signals between IPOPT's iterations and turns the exception that the
handler raises into a status; a native QP solver may do the same. Each test here raises
the signal from inside such a call, deterministically, and checks that the command ends
with 130 or 143 and writes nothing from the interrupted solve.
"""

import signal

import pytest
from support import record_small_trace

from qpbench import interrupts
from qpbench.cli.main import main
from qpbench.cli.signals import interrupts_raised
from qpbench.solvers import register, unregister
from qpbench.solvers.osqp_ import OSQPBackend

SIGNALS = [(signal.SIGINT, 130), (signal.SIGTERM, 143)]


@pytest.fixture(autouse=True)
def _handlers_put_back():
    """Every test starts with Python's own SIGINT handler, as a command run from a shell
    does (an earlier test of the session may have left another), and leaves the process's
    handlers and the note as it found them."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    for signum, handler in before.items():
        signal.signal(signum, handler)
    interrupts.clear()


def _ipopt_signalled(monkeypatch, signum, at_iteration=3):
    """Make every IPOPT of ``qpbench optimal`` send ``signum`` from its iteration callback.

    The signal is sent once, from inside IPOPT's Python callback (where CasADi catches
    what the handler raises); every later iteration asks IPOPT to stop, so that code that
    loses the interrupt still ends soon (with a status, not an answer).
    """
    casadi = pytest.importorskip("casadi")
    from qpbench.control import optimal_nlp

    optimal_nlp.require_casadi()
    real, kept, sent = casadi.nlpsol, [], []

    class SignalAt(casadi.Callback):
        def __init__(self, nx, ng):
            casadi.Callback.__init__(self)
            self.nx, self.ng, self.calls = nx, ng, 0
            self.construct("signal_at", {})

        def get_n_in(self):
            return casadi.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return casadi.nlpsol_out(i)

        def get_name_out(self, i):
            return "ret"

        def get_sparsity_in(self, i):
            size = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng}
            n = size.get(casadi.nlpsol_out(i))
            return casadi.Sparsity.dense(n) if n else casadi.Sparsity(0, 0)

        def eval(self, arg):
            self.calls += 1
            if self.calls == at_iteration and not sent:
                sent.append(signum)
                signal.raise_signal(signum)  # the handler runs here, inside IPOPT's callback
            return [1 if sent else 0]  # nonzero: IPOPT stops

    def nlpsol(name, plugin, nlp, opts):
        kept.append(SignalAt(nlp["x"].numel(), nlp["g"].numel()))  # CasADi keeps no reference
        return real(name, plugin, nlp, {**opts, "iteration_callback": kept[-1]})

    monkeypatch.setattr(casadi, "nlpsol", nlpsol)
    return sent


@pytest.mark.parametrize(("signum", "code"), SIGNALS)
def test_an_interrupt_inside_ipopt_stops_optimal_and_writes_no_lap(
        monkeypatch, run_dir, tmp_path, capsys, signum, code):
    sent = _ipopt_signalled(monkeypatch, signum)
    out = tmp_path / "optimal.npz"
    assert main(["optimal", "--from", str(run_dir), "--out", str(out)]) == code
    assert sent == [signum]  # the signal came from inside IPOPT, not before it
    assert not out.exists()
    captured = capsys.readouterr()
    assert "optimal lap of" not in captured.out and "wrote" not in captured.out
    assert captured.err.splitlines()[-1].startswith("qpbench: interrupted")
    assert captured.err.splitlines()[-1].endswith("; no lap is written")


class Swallowing(OSQPBackend):
    """OSQP behind a native layer that catches the interrupt and answers anyway."""

    name = "osqp-swallowing"

    def _solve(self):
        try:
            signal.raise_signal(self.signum)
        except KeyboardInterrupt:
            pass  # what a native solver's signal check does: stop, and return a status
        return super()._solve()


@pytest.mark.parametrize(("signum", "code"), SIGNALS)
def test_an_interrupt_a_qp_solver_swallows_stops_replay_and_writes_nothing(
        tmp_path, capsys, signum, code):
    trace = record_small_trace(tmp_path / "t.trace.npz")
    Swallowing.signum = signum
    register(Swallowing)
    try:
        out = tmp_path / "replay"
        assert main(["replay", str(trace), "--solvers", Swallowing.name,
                     "--out", str(out)]) == code
    finally:
        unregister(Swallowing.name)
    assert not out.exists() or not any(out.iterdir())
    assert capsys.readouterr().err.splitlines()[-1].startswith("qpbench: interrupted")


def test_the_note_is_raised_after_the_native_call_and_cleared_after_the_command():
    with interrupts_raised():
        try:
            signal.raise_signal(signal.SIGTERM)
        except KeyboardInterrupt:
            pass  # swallowed, as native code does
        assert interrupts.pending() == signal.SIGTERM
        with pytest.raises(interrupts.Terminated):
            interrupts.raise_pending()
        with pytest.raises(interrupts.Terminated):
            interrupts.raise_pending()  # it stays: no later native call goes on solving
    assert interrupts.pending() is None
    interrupts.raise_pending()  # the next command starts afresh
