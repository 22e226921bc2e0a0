"""The command-line entry points sit on the library, never the other way round; flock-export is one of them."""
import ast
import tomllib
from pathlib import Path

import pytest

from tests.helpers import REPO, run_cli

ENTRY_POINTS = {"flock_torchrl.train", "flock_torchrl.evaluate", "flock_torchrl.report", "flock_torchrl.export"}
PACKAGE = REPO / "flock_torchrl"


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(path: Path) -> set[str]:
    """Every module ``path`` imports, with ``from flock_torchrl import report`` counted as the submodule."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


LIBRARY = sorted(p for p in PACKAGE.rglob("*.py") if _module_name(p) not in ENTRY_POINTS)


def test_the_walk_finds_the_library_and_every_entry_point():
    modules = {_module_name(p) for p in PACKAGE.rglob("*.py")}
    assert ENTRY_POINTS <= modules and "flock_torchrl.evaluation" in modules and len(LIBRARY) > 20


@pytest.mark.parametrize("path", LIBRARY, ids=_module_name)
def test_no_library_module_imports_an_entry_point(path):
    assert not _imported(path) & ENTRY_POINTS


def test_an_import_of_an_entry_point_is_caught(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("from flock_torchrl import evaluate\nfrom flock_torchrl.report import Run\n")
    assert _imported(path) & ENTRY_POINTS == {"flock_torchrl.evaluate", "flock_torchrl.report"}


def test_flock_export_is_the_console_script_of_flock_torchrl_export():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["flock-export"] == "flock_torchrl.export:main"


def test_python_m_flock_torchrl_export_prints_its_usage():
    proc = run_cli("flock_torchrl.export", "--help")
    assert proc.stdout.startswith("usage: ") and "--command COMMAND" in proc.stdout
