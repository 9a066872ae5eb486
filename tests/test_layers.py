"""The layers hold: nav/ and vision/ stay pure (no hardware, no adapters, no I/O modules)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PURE_PACKAGES = ("nav", "vision")
FORBIDDEN_IMPORTS = {
    "robot", "tools", "serial", "pymavlink", "socket", "subprocess", "threading", "time",
    "logging", "asyncio", "requests", "urllib",
}
FORBIDDEN_CALLS = {"open", "print", "input"}


def _modules() -> list[Path]:
    return sorted(p for pkg in PURE_PACKAGES for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_pure_package_imports_no_adapters(path: Path) -> None:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            names = []
        for name in names:
            assert name.split(".")[0] not in FORBIDDEN_IMPORTS, (
                f"{path.relative_to(ROOT)}:{node.lineno} imports {name}: nav/ and vision/ "
                "must stay pure (no I/O, clocks or adapters)")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in FORBIDDEN_CALLS, (
                f"{path.relative_to(ROOT)}:{node.lineno} calls {node.func.id}(): no I/O in "
                "nav/ or vision/")


def test_there_are_pure_modules_to_check() -> None:
    assert len(_modules()) >= 6
