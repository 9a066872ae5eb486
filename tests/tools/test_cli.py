"""The console script: every documented command is present and help works."""

from __future__ import annotations

import importlib

import pytest

from tools import cli


@pytest.mark.parametrize("modname", [m for _, m, _ in cli.COMMANDS + cli.BENCHES])
def test_every_registered_command_module_exists(modname: str) -> None:
    module = importlib.import_module(modname)
    assert callable(module.configure) and callable(module.run)


def test_help_lists_commands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for name, _, _ in cli.COMMANDS:
        assert name in out
    assert "bench" in out


def test_a_missing_package_is_one_line_naming_it(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    # a broken install (numba missing, say) must not end in a traceback
    real_import = importlib.import_module

    def import_module(name: str, package: str | None = None):
        if name == "tools.detect":
            raise ModuleNotFoundError("No module named 'numba'", name="numba")
        return real_import(name, package)

    monkeypatch.setattr(cli.importlib, "import_module", import_module)
    assert cli.main(["detect", "--help"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'numba'" in err and "not installed" in err
