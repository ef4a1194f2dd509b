"""The import contract in pyproject.toml bites: an upward import fails ``lint-imports``.

Each test runs ``lint-imports`` on a copy of the package tree (``qpbench/``,
``formulations/``, ``pyproject.toml``) in a temporary directory, first on ``PYTHONPATH``
and the working directory, so that the copy is what it analyses, not the installed package.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT_IMPORTS = shutil.which(
    "lint-imports", path=os.pathsep.join([str(Path(sys.executable).parent),
                                          os.environ.get("PATH", "")]))
LAYERS = "Layers: each package imports only the layers below it"
FORMULATIONS = "The formulation layer knows nothing of qpbench"
REPORTS = "Reports are made from files: no solver, controller or run"

pytestmark = pytest.mark.skipif(LINT_IMPORTS is None, reason="lint-imports is not installed")


def tree_copy(tmp_path):
    """The package tree and its contract, copied into ``tmp_path``."""
    for name in ("qpbench", "formulations"):
        shutil.copytree(ROOT / name, tmp_path / name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def lint_imports(tree):
    """``lint-imports`` run in ``tree``: its exit code and its output."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(tree), *filter(None, [os.environ.get("PYTHONPATH")])])}
    done = subprocess.run([LINT_IMPORTS, "--no-cache", "--no-logo"], cwd=tree, env=env,
                          capture_output=True, text=True, timeout=300)
    return done.returncode, done.stdout + done.stderr


def test_the_unmodified_tree_keeps_every_contract(tmp_path):
    code, out = lint_imports(tree_copy(tmp_path))
    assert code == 0, out
    for contract in (LAYERS, FORMULATIONS, REPORTS):
        assert f"{contract} KEPT" in out


@pytest.mark.parametrize(("module", "line", "contract", "import_"), [
    ("qpbench/world/geometry.py", "from qpbench.cli import main", LAYERS,
     "qpbench.world.geometry -> qpbench.cli"),
    ("formulations/qp.py", "import qpbench", FORMULATIONS, "formulations.qp -> qpbench"),
    ("qpbench/report/markdown.py", "from qpbench.solvers import known", REPORTS,
     "qpbench.report.markdown -> qpbench.solvers"),
], ids=["world-imports-cli", "formulations-imports-qpbench", "report-imports-solvers"])
def test_an_upward_import_breaks_its_contract(tmp_path, module, line, contract, import_):
    tree = tree_copy(tmp_path)
    path = tree / module
    path.write_text(f"{path.read_text()}\n{line}  # noqa: E402, F401\n")
    code, out = lint_imports(tree)
    assert code != 0
    assert f"{contract} BROKEN" in out
    assert import_ in out  # the added line, not some other break
