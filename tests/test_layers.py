"""The import layers hold: common <- levels <- model | data <- experiment | analysis <- CLI.

The contract is `[tool.importlinter]` in pyproject.toml. import-linter reads the import
graph from files, but the editable install reaches `soclab.*` through an import hook, so
the test lays the six folders out as a real `soclab/` package in a temporary directory
and lints that. The second test plants a back-import in such a copy and checks the
contract catches it, so a green run means something.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("common", "levels", "model", "data", "analysis", "experiment")

pytest.importorskip("importlinter")


def mirror(dest: Path) -> Path:
    """Copy the layer folders into ``dest/soclab`` (a regular package) and return it."""
    pkg = dest / "soclab"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    for name in LAYERS:
        shutil.copytree(
            ROOT / name, pkg / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
        )
    return pkg


def lint(where: Path) -> subprocess.CompletedProcess[str]:
    """Run lint-imports with the project's contract on the copy under ``where``."""
    code = (
        "import sys; sys.path.insert(0, '.');"
        "from importlinter.cli import lint_imports;"
        f"sys.exit(lint_imports(config_filename={str(ROOT / 'pyproject.toml')!r},"
        " no_cache=True, no_logo=True))"
    )
    return subprocess.run(
        [sys.executable, "-c", code], cwd=where, capture_output=True, text=True, timeout=120
    )


def test_layer_contract_holds(tmp_path):
    mirror(tmp_path)
    res = lint(tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "2 kept, 0 broken" in res.stdout


@pytest.mark.parametrize(
    ("module", "back_import", "broken"),
    [
        # levels reaching up to an agent (what screenshot used to do).
        ("levels/screenshot.py", "from soclab.experiment import bot", "Layers"),
        # model and data are independent of each other.
        ("model/ccl.py", "from soclab.data import schema", "Layers"),
        # experiment and analysis are independent of each other.
        ("analysis/measures.py", "from soclab.experiment import session", "Layers"),
        # nothing imports the command line.
        ("analysis/fit.py", "from soclab.analysis import fit_cli", "The command line"),
    ],
)
def test_a_back_import_breaks_the_contract(tmp_path, module, back_import, broken):
    pkg = mirror(tmp_path)
    target = pkg / module
    target.write_text(target.read_text() + f"\n{back_import}  # planted by the test\n")
    res = lint(tmp_path)
    assert res.returncode == 1, res.stdout + res.stderr
    assert "1 kept, 1 broken" in res.stdout
    assert broken in res.stdout.split("Broken contracts")[1]
