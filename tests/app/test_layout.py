"""The shape of ``app``: no module imports another's private names and the mission runner
and the 3D view share their types through :mod:`app.services.types` (issue #12)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[2] / "app"

pytestmark = pytest.mark.fast


def _imports(path: Path) -> list[ast.ImportFrom]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [node for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]


PROJECT = ("app", "sim", "models", "db")


def _ours(module: str | None) -> bool:
    return module is not None and module.split(".")[0] in PROJECT


def test_no_module_imports_a_private_name_of_another() -> None:
    """Of the project's own modules; viser's internals the console relies on are
    pinned and checked by tests/app/test_viser_contract.py and test_loadtest.py."""
    private = [
        f"{path.relative_to(APP.parent)}: from {node.module} import {alias.name}"
        for path in APP.rglob("*.py")
        for node in _imports(path)
        for alias in node.names
        if _ours(node.module) and alias.name.startswith("_") and not alias.name.startswith("__")
    ]
    assert private == []


def test_the_runner_and_the_view_do_not_import_each_other() -> None:
    runner = {node.module for node in _imports(APP / "services" / "runner.py")}
    scene = {node.module for node in _imports(APP / "viewer" / "scene.py")}
    assert not any(m and m.startswith("app.viewer") for m in runner)
    assert "app.services.runner" not in scene


_SQL = re.compile(r"\.query\(|\bSELECT\b|\bINSERT\b|\bUPDATE\b .* SET\b|\bDELETE FROM\b")


def test_no_sql_above_db() -> None:
    """Every query is a function of ``db`` (``closed_loop`` keeps no database)."""
    found = [
        f"{path.relative_to(APP.parent)}:{number}"
        for path in APP.rglob("*.py")
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if _SQL.search(line)
    ]
    assert found == []
