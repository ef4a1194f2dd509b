"""What a new user meets first: the help texts and the line a usage error prints."""

from __future__ import annotations

import pytest

from qpbench.cli import texts
from qpbench.cli.main import _with_default_command, main
from qpbench.cli.parser import SUBCOMMANDS, build_parser
from qpbench.solvers import MODES, PROFILES


def _help(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as stop:
        main([*argv, "--help"])
    assert stop.value.code == 0
    return capsys.readouterr().out


def test_the_top_help_says_what_qpbench_does_how_to_run_it_and_its_exit_codes(capsys):
    text = _help(capsys)
    assert "``" not in text  # no developer docstring markup
    assert "qpbench run --help" in text
    assert "examples:" in text and "qpbench --solvers piqp,osqp" in text
    for code in ("0 success", "1 a comparison", "2 bad usage"):
        assert code in text
    for sub in SUBCOMMANDS:
        assert sub in text


def test_the_run_help_explains_modes_profiles_and_constraint_forms(capsys):
    text = _help(capsys, "run")
    for word in (*MODES, *PROFILES, "paper", "safe", "1e-3", "1e-9"):
        assert word in text
    assert "--solvers" in text and "--constraints" in text and "examples:" in text


POSITIONAL = {"replay": ["t.npz"], "export": ["t.npz", "--out", "q.npz"], "report": ["d"],
              "compare": ["a", "b"], "history": ["a"], "track": ["loop"], "sweep": ["s.toml"],
              "merge": ["a", "b", "--out", "m"]}
"""Each subcommand's required arguments, so that the unknown option is the only fault."""


@pytest.mark.parametrize("sub", SUBCOMMANDS)
def test_an_unknown_option_names_the_subcommand_whose_help_lists_the_options(capsys, sub):
    with pytest.raises(SystemExit) as stop:
        main([sub, *POSITIONAL.get(sub, []), "--no-such-option"])
    assert stop.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("qpbench: error: ")
    assert "--no-such-option" in line
    assert line.endswith(f"(see 'qpbench {sub} --help')")


def test_an_unknown_option_of_the_default_subcommand_points_to_run(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--no-such-option"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().endswith("(see 'qpbench run --help')")


def test_list_explains_its_modes_and_update_codes(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "update: what a hot workspace takes in place" in out
    assert "l and u (the row bounds)" in out and "modes: cold" in out
    assert "qpbench[" not in out  # not on PyPI: a checkout's extra is '.[extra]'


@pytest.mark.parametrize("argv", [["--solvers=--"], ["run", "--laps=--"], ["--track=--"],
                                  ["replay", "t.npz", "--repeats=--"],
                                  ["compare", "a", "b", "--lap-tol=--"]])
def test_an_option_given_the_end_of_options_marker_as_its_value_is_one_line(capsys, argv):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "expected a value, got '--'" in line


def test_the_command_does_not_load_the_optional_casadi_until_it_is_needed():
    """Every qpbench process (each case's worker too) imports the CLI; CasADi is large."""
    import subprocess
    import sys

    code = "import sys, qpbench.cli.main; print('casadi' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=120)
    assert done.stdout.strip() == "False"


def _examples(text: str) -> list[tuple[list[str], str]]:
    """Each example of a help epilog: the command's argv and what its text says it runs."""
    out: list[tuple[list[str], str]] = []
    for line in text.splitlines():
        if line.startswith("  qpbench "):
            out.append((line.split()[1:], ""))
        elif line.startswith("      ") and out:
            out[-1] = (out[-1][0], f"{out[-1][1]} {line.strip()}".strip())
    return out


@pytest.mark.parametrize("epilog", [texts.EPILOG, texts.RUN_EPILOG], ids=["top", "run"])
def test_every_example_says_what_it_runs_and_runs_what_it_says(epilog):
    examples = _examples(epilog)
    assert len(examples) >= 4
    parser = build_parser()
    for argv, said in examples:
        assert said, f"'qpbench {' '.join(argv)}' has no words saying what it runs"
        args = parser.parse_args(_with_default_command(argv))
        if args.command != "run":
            continue
        forms = args.constraints.split(",")
        if "paper's experiment" in said or "as its authors posed it" in said:
            assert forms == ["paper"], argv
        if "safe form" in said:
            assert "safe" in forms, argv
        if "both constraint forms" in said:
            assert sorted(forms) == ["paper", "safe"], argv
