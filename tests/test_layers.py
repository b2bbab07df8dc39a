"""The import layers hold: common <- levels <- model | data <- experiment <- analysis <- cli,
and no two modules import each other (no import cycle at all).

The contract is `[tool.importlinter]` in pyproject.toml. import-linter reads the import
graph from files, but the editable install reaches `soclab.*` through an import hook, so
the tests lay the seven folders out as a real `soclab/` package in a temporary directory
and lint that. Other tests plant a back-import or a cycle in such a copy and check it is
caught, so a green run means something.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("common", "levels", "model", "data", "experiment", "analysis", "cli")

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
    ("module", "back_import", "broken", "tally"),
    [
        # levels reaching up to an agent (a screenshot tool that built its own bot).
        (
            "levels/screenshot.py",
            "from soclab.experiment import bot",
            ("Layers",),
            "1 kept, 1 broken",
        ),
        # model and data are independent of each other.
        ("model/ccl.py", "from soclab.data import schema", ("Layers",), "1 kept, 1 broken"),
        # the app does not reach up into the analysis.
        (
            "experiment/session.py",
            "from soclab.analysis import measures",
            ("Layers",),
            "1 kept, 1 broken",
        ),
        # nothing imports the command line: both contracts say so.
        (
            "analysis/fit/optimise.py",
            "from soclab.cli import fit",
            ("Layers", "The command line"),
            "0 kept, 2 broken",
        ),
    ],
)
def test_a_back_import_breaks_the_contract(tmp_path, module, back_import, broken, tally):
    pkg = mirror(tmp_path)
    target = pkg / module
    target.write_text(target.read_text() + f"\n{back_import}  # planted by the test\n")
    res = lint(tmp_path)
    assert res.returncode == 1, res.stdout + res.stderr
    assert tally in res.stdout
    for name in broken:
        assert name in res.stdout.split("Broken contracts")[1]


def import_cycles(where: Path) -> list[list[str]]:
    """Every import cycle among the modules of the ``soclab`` copy under ``where``.

    grimp (import-linter's graph builder) reads every import, also those inside
    functions; those under ``if TYPE_CHECKING`` never run and are left out. The cycles
    are the strongly connected components of more than one module (Tarjan's algorithm).
    """
    code = f"""
import json, sys
sys.path.insert(0, {str(where)!r})
import grimp
g = grimp.build_graph("soclab", cache_dir=None, exclude_type_checking_imports=True)
print(json.dumps({{m: sorted(g.find_modules_directly_imported_by(m)) for m in g.modules}}))
"""
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    graph: dict[str, list[str]] = json.loads(res.stdout)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return cycles


def test_no_module_imports_another_that_imports_it(tmp_path):
    mirror(tmp_path)
    cycles = import_cycles(tmp_path)
    assert cycles == [], f"import cycles: {cycles}"


@pytest.mark.parametrize(
    ("module", "planted"),
    [
        # a pair importing each other, at load time
        ("levels/geometry.py", "from soclab.levels import engine"),
        # a longer loop through a lazy import: agent -> engine -> geometry -> agent
        ("levels/geometry.py", "def _planted():\n    from soclab.model import agent"),
    ],
)
def test_a_planted_cycle_is_found(tmp_path, module, planted):
    pkg = mirror(tmp_path)
    target = pkg / module
    target.write_text(target.read_text() + f"\n\n{planted}  # planted by the test\n")
    cycles = import_cycles(tmp_path)
    assert any("soclab." + module.removesuffix(".py").replace("/", ".") in c for c in cycles), (
        cycles
    )
