"""Fuzz every YAML configuration loader: each shipped config/*.yaml with fields replaced,
removed or added (hostile scalars: `yes`, "1", .nan, 1e999, huge integers, ...) and its
bytes mutated. A loader either returns its model or raises InputError (exit 2); nothing
else may escape. The loaders are found, not listed: every `load_*` function of a module
named *config* in avloc's packages that loads a shipped YAML file."""

from __future__ import annotations

import argparse
import functools
import importlib
import inspect
import pkgutil
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from config.errors import InputError
from tests.fuzz.conftest import count_example, fuzz_settings
from tests.fuzz.strategies import bytes_mutation, mutated

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("config", "robot", "vision", "nav", "tools")


def _loaders() -> list[tuple[str, Callable[[Path], object], Path]]:
    found = []
    yamls = sorted(ROOT.glob("config/*.yaml")) + sorted(ROOT.glob("robot/*.yaml"))
    for package in PACKAGES:
        pkg = importlib.import_module(package)
        for info in pkgutil.iter_modules(pkg.__path__):
            if "config" not in info.name and info.name != "compose":
                continue
            module = importlib.import_module(f"{package}.{info.name}")
            for name, fn in inspect.getmembers(module, inspect.isfunction):
                if not name.startswith("load_") or fn.__module__ != module.__name__:
                    continue
                for path in yamls:
                    try:
                        fn(path)
                    except (InputError, TypeError):
                        continue
                    found.append((f"{module.__name__}.{name}[{path.name}]", fn, path))
    return found


@functools.cache
def _cli_parser() -> argparse.ArgumentParser:
    from tools.cli import build_parser

    return build_parser(["hil"])  # only tools/hil.py is imported


def _load_hil(path: Path) -> object:
    """config/hil.yaml as `avloc hil --config PATH` reads it (tools/hil.py rig_config)."""
    from tools.hil import rig_config

    return rig_config(_cli_parser().parse_args(["hil", "--config", str(path)]))


# Loaders that take more than a path, each with the shipped file it reads.
EXTRA = [("tools.hil.rig_config[hil.yaml]", _load_hil, ROOT / "config" / "hil.yaml")]
LOADERS = _loaders() + EXTRA


def test_every_shipped_yaml_has_a_loader() -> None:
    covered = {path.name for _, _, path in LOADERS}
    shipped = {p.name for p in ROOT.glob("config/*.yaml")}
    assert shipped <= covered, f"YAML files no loader reads: {sorted(shipped - covered)}"


def _load(fn: Callable[[Path], object], path: Path, text: bytes) -> None:
    path.write_bytes(text)
    try:
        fn(path)
    except InputError as err:
        message = str(err)
        assert "\n" not in message and len(message) <= 400
        assert str(path) in message


@pytest.mark.parametrize("name,fn,path", LOADERS, ids=[n for n, _, _ in LOADERS])
def test_mutated_yaml(name, fn, path, tmp_path: Path) -> None:
    doc = yaml.safe_load(path.read_text())
    target = tmp_path / path.name

    @fuzz_settings(6, 0.04 / max(1, len(LOADERS)))
    @given(mutated(doc))
    def run(data) -> None:
        count_example(f"configs mutated {name}")
        _load(fn, target, yaml.safe_dump(data, allow_unicode=True).encode())

    run()


HOSTILE_YAML_SCALARS = st.sampled_from([
    "yes", "no", "on", "off", "~", ".nan", ".inf", "-.inf", "1e999", "0x1F", "0o17",
    "1_000", "12:30", "2001-12-14", "'1.0'", "\"\"", "[]", "{}", "!!binary aGk=", "&a [*a]",
    "9" * 60, "-" + "9" * 5000, "!!python/object:os.system", "*undefined", "[" * 200,
    "{a: 1, a: 2}", "\"\\xe9\"", "|\n  text", "? [1, 2]\n: x"])


@pytest.mark.parametrize("name,fn,path", LOADERS, ids=[n for n, _, _ in LOADERS])
def test_yaml_text(name, fn, path, tmp_path: Path) -> None:
    """A scalar of the shipped text replaced by hostile YAML text, or its bytes mutated."""
    text = path.read_bytes()
    lines = text.split(b"\n")
    scalar_lines = [i for i, ln in enumerate(lines)
                    if b":" in ln and not ln.strip().startswith(b"#")
                    and ln.split(b":", 1)[1].split(b"#")[0].strip()]
    target = tmp_path / path.name

    @fuzz_settings(4, 0.02 / max(1, len(LOADERS)))
    @given(st.one_of(
        st.tuples(st.sampled_from(scalar_lines), HOSTILE_YAML_SCALARS).map(
            lambda t: b"\n".join(
                ln if i != t[0] else ln.split(b":", 1)[0] + b": " + t[1].encode()
                for i, ln in enumerate(lines))),
        bytes_mutation(text)))
    def run(data: bytes) -> None:
        count_example(f"configs text {name}")
        _load(fn, target, data)

    run()
