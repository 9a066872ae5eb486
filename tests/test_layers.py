"""The layers hold: nav/ and vision/ stay pure (no hardware, no adapters, no I/O modules)."""

from __future__ import annotations

import ast
import subprocess
import sys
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
            assert not (name.startswith("config") and name != "config.errors"), (
                f"{path.relative_to(ROOT)}:{node.lineno} imports {name}: nav/ and vision/ "
                "import nothing from config/ but config.errors (schemas live beside their "
                "code; robot/ and tools/ load the files)")
            assert name.split(".")[0] not in FORBIDDEN_IMPORTS, (
                f"{path.relative_to(ROOT)}:{node.lineno} imports {name}: nav/ and vision/ "
                "must stay pure (no I/O, clocks or adapters)")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in FORBIDDEN_CALLS, (
                f"{path.relative_to(ROOT)}:{node.lineno} calls {node.func.id}(): no I/O in "
                "nav/ or vision/")


def test_there_are_pure_modules_to_check() -> None:
    assert len(_modules()) >= 6


def _loaded_after_import(module: str, watched: tuple[str, ...]) -> list[str]:
    """Which of `watched` a fresh interpreter has loaded after `import module`."""
    code = (f"import sys, {module}; "
            f"print(' '.join(m for m in {watched!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True)
    return out.stdout.split()


@pytest.mark.parametrize("module", ["nav.ekf", "nav.sources", "nav.control", "nav.nav_config"])
def test_nav_loads_neither_opencv_nor_yaml(module: str) -> None:
    # Indirect imports count: nav/ once reached OpenCV and YAML through config/ schemas.
    assert _loaded_after_import(module, ("cv2", "yaml", "config.loader", "vision")) == []


def test_the_leaf_module_imports_nothing_of_avloc() -> None:
    loaded = _loaded_after_import("config.errors", ("nav", "vision", "robot", "tools",
                                                    "config.loader", "config.compose", "yaml",
                                                    "pydantic"))
    assert loaded == []


def test_the_cli_starts_without_the_heavy_libraries() -> None:
    # `avloc --help` and an error exit stay fast because tools/cli.py imports only the
    # subcommand it runs (`avloc bench startup` measures the time itself).
    loaded = _loaded_after_import("tools.cli", ("numpy", "pydantic", "cv2", "scipy", "yaml",
                                                "tools.locate", "vision", "nav", "robot"))
    assert loaded == []
