"""Every message is one line, whatever its input holds (issue 32, class 6).

Paths and values holding newlines, carriage returns, terminal escapes, Unicode line
separators or NUL are given to every command where it takes a path or a name: each answer
is exit code 2 and one line of printable text, in which the hostile name is shown
escaped (:func:`qpbench.untrusted.shown`).
"""

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import one_error

from qpbench.untrusted import escaped, shown

SMALL_RUN = Path(__file__).parent / "data" / "small-run"
HOSTILE = ["\n", "\r\n", "\x1b[31m", "\u2028", "\x85", "\t", "\x7f", "\x00", "\udcff"]
"""What a name may hold that would break a line, colour a terminal or not print."""
SLOTS = {
    "track": ["track", "P"],
    "run --track": ["run", "--track", "P", "--out", "O/run"],
    "run --plant-file": ["run", "--plant", "nonlinear", "--plant-file", "P", "--out", "O/run"],
    "run --solvers": ["run", "--solvers", "N", "--out", "O/run"],
    "run --out": ["run", "--solvers", "osqp", "--out", "P/deeper"],  # P: a file or nothing
    "run --resume": ["run", "--resume", "P"],
    "replay": ["replay", "P", "--solvers", "osqp", "--out", "O/replay"],
    "replay --solvers": ["replay", str(SMALL_RUN / "results.json"), "--solvers", "N"],
    "export": ["export", "P", "--step", "0", "--out", "O/qp.npz"],
    "sweep": ["sweep", "P", "--out", "O/sweep"],
    "report": ["report", "P"],
    "compare": ["compare", "P", str(SMALL_RUN)],
    "history": ["history", "P", "--out", "O/h.png"],
    "history --metric": ["history", str(SMALL_RUN), "--metric", "N", "--out", "O/h.png"],
    "optimal --from": ["optimal", "--from", "P", "--out", "O/o.npz"],
    "merge": ["merge", "P", str(SMALL_RUN), "--out", "O/merged"],
    "tradeoff --resume": ["tradeoff", "--resume", "P"],
    "unknown option": ["run", "--solvers", "osqp", "--N"],
}


def _filled(token, path, name, place):
    """A template's token with the hostile path (P), name (N) and a place to write (O)."""
    if token.startswith("P"):
        return str(path) + token[1:]
    if token in ("N", "--N"):
        return token.replace("N", name)
    return token.replace("O/", f"{place}/")


def _name(hostile, text):
    """A name of ``text`` around one hostile piece (a file name: no slash)."""
    return (text[: len(text) // 2] + hostile + text[len(text) // 2:]).replace("/", "_") or "x"


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(slot=st.sampled_from(sorted(SLOTS)), hostile=st.sampled_from(HOSTILE),
       text=st.text(st.characters(codec="utf-8"), max_size=8),
       exists=st.booleans())
def test_every_message_is_one_printable_line_showing_the_name_escaped(
        capsys, slot, hostile, text, exists):
    name = _name(hostile, text)
    with tempfile.TemporaryDirectory() as tmp:
        place = Path(tmp)
        path = place / name
        if (exists or slot == "run --out") and "\x00" not in name:  # a run in P would fly
            path.write_bytes(b"\x1b[2J not what it should be\n\nat all")  # damaged content
        argv = [_filled(a, path, name, place) for a in SLOTS[slot]]
        err = one_error(capsys, argv)
    line = err.removesuffix("\n")
    assert line.isprintable(), repr(err)
    assert escaped(name.strip()) in line or escaped(name) in line, (slot, err)


@pytest.mark.parametrize("text", ["a\nb", "\x1b[31mred", "tab\there", "line\u2028sep"])
def test_shown_is_one_quoted_printable_line(text):
    out = shown(text)
    assert out.isprintable() and out.startswith("'") and out.endswith("'")
    assert shown(Path(text)) == out
    assert shown(b"\xff" + text.encode()) == f"'\\udcff{out[1:]}"  # a byte that is not text
