"""CONTRIBUTING.md's recipes match the code, and the README's links and commands hold.

The backend recipe is checked in both directions: every file it names exists and every
name it gives (``path``, ``NAME``) is defined in that file; and every registered backend
is in each place the recipe names (its module and class, its profile row, its extra, its
colour, its tests, its row in the docs), so a backend wired in one more place, or one
fewer, fails here until the recipe or the backend is mended.
"""

import ast
import importlib
import re
from pathlib import Path

import pytest

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

from qpbench import solvers
from qpbench.report.palette import SOLVER_COLOURS
from qpbench.solvers.profiles import TOLERANCE_SETTINGS

ROOT = Path(__file__).parent.parent
CONTRIBUTING = (ROOT / "CONTRIBUTING.md").read_text()
PATH = r"`((?:qpbench|formulations|tests|docs)/[\w/.-]+|pyproject\.toml)`"
NAMED = re.compile(PATH + r",\s+`(\w+)`")
RECIPES = ("Add a backend", "Add a form", "Add a report figure", "Add a command-line option")
INSTALLED = set(solvers.available())
NATIVE = sorted(solvers._KNOWN)


def recipe(title):
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", CONTRIBUTING, re.M | re.S)
    assert match, f"CONTRIBUTING.md has no section '## {title}'"
    return match.group(1)


def defines(path, name):
    """Whether ``name`` is assigned, or a function or class, at the top of ``path``."""
    for node in ast.parse(path.read_text()).body:
        targets = (node.targets if isinstance(node, ast.Assign) else
                   [node.target] if isinstance(node, ast.AnnAssign) else [])
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return True
        if isinstance(node, ast.FunctionDef | ast.ClassDef) and node.name == name:
            return True
    return False


@pytest.mark.parametrize("title", RECIPES)
def test_every_file_a_recipe_names_exists(title):
    named = re.findall(PATH, recipe(title))
    assert named
    templates = ("NAME", "FORM", "test_X")
    missing = [p for p in named if not any(t in p for t in templates) and not (ROOT / p).exists()]
    assert not missing, f"{title}: {missing}"


@pytest.mark.parametrize("title", RECIPES)
def test_every_name_a_recipe_gives_is_defined_where_it_says(title):
    pairs = NAMED.findall(recipe(title))
    for path, name in pairs:
        if path.endswith(".py") and "NAME" not in path and "FORM" not in path:
            assert defines(ROOT / path, name), f"{title}: {path} defines no {name}"


def test_the_backend_recipe_names_every_place_this_test_checks():
    text = recipe("Add a backend")
    for place in ("qpbench/solvers/__init__.py`, `_KNOWN", "qpbench/solvers/profiles.py`, "
                  "`TOLERANCE_SETTINGS", "pyproject.toml", "qpbench/report/palette.py`, "
                  "`SOLVER_COLOURS", "tests/test_backends.py", "docs/backends.md"):
        assert place in text, place


def _module_path(name):
    return ROOT / (solvers._KNOWN[name].module.replace(".", "/") + ".py")


@pytest.mark.parametrize("name", NATIVE)
def test_every_backend_has_its_module_and_class(name):
    info = solvers._KNOWN[name]
    path = _module_path(name)
    assert path.exists(), path
    assert defines(path, info.cls), f"{path} defines no {info.cls}"


def _installed(name):
    return pytest.param(name, marks=pytest.mark.skipif(name not in INSTALLED,
                                                       reason=f"{name} is not installed"))


@pytest.mark.parametrize("name", [_installed(n) for n in NATIVE])
def test_every_backend_has_a_profile_row_and_an_extra_that_installs_it(name):
    cls = importlib.import_module(solvers._KNOWN[name].module).__dict__[solvers._KNOWN[name].cls]
    assert cls.name == name
    assert cls.solver in TOLERANCE_SETTINGS, f"profiles.py has no row for '{cls.solver}'"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    wanted = project["dependencies"] if cls.extra == "" else extras[cls.extra]
    assert any(re.match(rf"{re.escape(cls.package)}\b", req) for req in wanted), \
        f"'{cls.package}' is not in the {cls.extra or 'core'} dependencies"
    assert cls.extra in ("", "all") or f"qpbench[{cls.extra}]" in extras["all"]


@pytest.mark.parametrize("name", NATIVE)
def test_every_backend_has_its_colour_its_tests_and_its_docs_row(name):
    assert name in SOLVER_COLOURS
    tests = [p for p in (ROOT / "tests").glob("test_*.py")
             if p.name not in ("test_contributing.py", "test_palette.py")
             and re.search(rf"[\"']{re.escape(name)}[\"'/]", p.read_text())]
    assert tests, f"no test names '{name}'"
    assert re.search(rf"^\| `{re.escape(name)}`", (ROOT / "docs/backends.md").read_text(), re.M)


def _links(path):
    text = path.read_text()
    return [m for m in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
            if "://" not in m]


@pytest.mark.parametrize("doc", ["README.md", "CONTRIBUTING.md"])
def test_the_top_level_pages_link_only_to_files_that_exist(doc):
    missing = [link for link in _links(ROOT / doc) if not (ROOT / link).exists()]
    assert not missing


def test_the_readme_stays_short_and_its_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    assert "pip install '.[all]' && python -m pytest -q\n" in readme
    assert "\npython -m pytest -q\n" in (ROOT / ".ci" / "run").read_text()
    assert "qpbench --solvers piqp,osqp --constraints paper --jobs 2" in readme


COMMIT = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")
DATED = {"measurements.md", "paper.md", "results-format.md"}
"""The pages that may name commits: the dated measurements, the reproduction's results and
the history of the results format's fields."""


@pytest.mark.parametrize("page", sorted(p.name for p in (ROOT / "docs").glob("*.md")
                                         if p.name not in DATED))
def test_reference_pages_leave_dated_figures_to_the_measurements_page(page):
    assert not COMMIT.findall((ROOT / "docs" / page).read_text())
