"""`avloc`: one console script, one subcommand per tool.

Each subcommand lives in its own module under tools/ exposing
``configure(parser: argparse.ArgumentParser) -> None`` and ``run(args) -> int``.
avloc's own errors (config.errors.AvlocError) become one line on stderr and their exit
code: 2 for malformed input, 3 for degenerate geometry. A bad option is one line too
(exit 2; tools/options.py checks them at parse time). numpy's RuntimeWarnings (overflow,
invalid values) are not shown: a computation that goes wrong raises an AvlocError. A
package missing from the environment is one line naming it (exit 1). Any other exception
is a bug: one "internal error" line and exit 1, never a traceback.

Start-up: only the subcommand on the command line is imported (`avloc --help` imports
none), so a command pays for OpenCV, the EKF or the simulator only if it uses them
(`avloc bench startup` measures it).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Sequence
from types import ModuleType
from typing import NoReturn

from config.errors import AvlocError, bounded

# (name, module, one-line help)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("locate", "tools.locate", "triangulate a target from two or more views (JSON in, JSON out)"),
    ("detect", "tools.detect", "find the target in images"),
    ("calibrate", "tools.calibrate", "calibrate a camera: chessboard, focal length, DLT"),
    ("replay", "tools.replay", "re-run navigation and vision on logged runs (--set, --workers)"),
    ("run", "tools.run", "run a mission: see, drive, see again, locate (--sim or hardware)"),
    ("nmea", "tools.nmea", "decode an NMEA log or a live GPS/compass port, one line per fix"),
    ("hil", "tools.hil", "hardware in the loop: the simulated robot on real serial ports"),
    ("camera", "tools.camera", "check a camera: capture frames from a device, URL, file or folder"),
    ("mavlink", "tools.mavlink", "check an autopilot link (or a .tlog): telemetry as JSON lines"),
)
BENCHES: tuple[tuple[str, str, str], ...] = (
    ("locate", "tools.bench_locate", "time `locate`, single problems and batches"),
    ("nav", "tools.bench_nav", "navigation accuracy and EKF cost on the simulated robot"),
    ("mission", "tools.bench_mission", "simulated missions: wall time, replay, log, accuracy"),
    ("vision", "tools.bench_vision", "detection rate, accuracy and speed on rendered images"),
    ("io", "tools.bench_io", "NMEA decode rate and RoboClaw round trip on a pty"),
    ("startup", "tools.bench_startup", "start-up time of `avloc` commands against bare python"),
    ("accuracy", "tools.bench_accuracy",
     "range error vs the thesis's tables and the Cramér–Rao bound, geometry and pipeline"),
)


def _module(name: str) -> ModuleType | None:
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as err:
        if err.name == name:  # the tool is not part of this build; anything else is a bug
            return None
        raise


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming the option (and exit 2)."""

    def error(self, message: str) -> NoReturn:
        command = " ".join(self.prog.split()[:2])  # "avloc calibrate", not "... focal"
        self.exit(2, f"{command}: error: {bounded(message)} (see {self.prog} --help)\n")


def _selected(argv: Sequence[str], table: tuple[tuple[str, str, str], ...]) -> str | None:
    """The name of `table`'s command that argv selects (its first non-option word), if any."""
    names = {name for name, _, _ in table}
    for word in argv:
        if not word.startswith("-"):
            return word if word in names else None
    return None


def _add_commands(subparsers: argparse._SubParsersAction,
                  table: tuple[tuple[str, str, str], ...], selected: str | None,
                  configure_all: bool) -> None:
    """One subparser per command; only the selected one (or all) imports its module."""
    for name, modname, help_text in table:
        if not (configure_all or name == selected):
            subparsers.add_parser(name, help=help_text, description=help_text)
            continue
        module = _module(modname)
        if module is None:
            continue
        p = subparsers.add_parser(name, help=help_text, description=help_text)
        module.configure(p)
        p.set_defaults(handler=module.run)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The `avloc` parser; with `argv`, only the subcommand it names is configured
    (imported), else every one."""
    configure_all = argv is None
    words = list(argv or ())
    command = _selected(words, COMMANDS + (("bench", "", ""),))
    bench = None
    if command == "bench":
        bench = _selected(words[words.index("bench") + 1:], BENCHES)
    parser = OneLineParser(
        prog="avloc", description="Locate a target by motion stereo from a ground robot.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_commands(sub, COMMANDS, command, configure_all)
    bench_parser = sub.add_parser("bench", help="benchmarks: print tables and write them to files")
    _add_commands(bench_parser.add_subparsers(dest="bench", metavar="BENCH", required=True),
                  BENCHES, bench, configure_all)
    return parser


def missing_package(err: ModuleNotFoundError) -> str:
    """The one line for an import that fails because a package is not installed."""
    return (f"avloc: error: the Python package {err.name!r} is not installed: this environment "
            f"is incomplete (run `make .venv/.installed`, or `pip install .` in avloc's folder)")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(argv)
    except ModuleNotFoundError as err:  # a broken install, not a bug of the command
        print(missing_package(err), file=sys.stderr)
        return 1
    try:
        args = parser.parse_args(argv)
        if not hasattr(args, "handler"):  # a registered tool that is not part of this build
            parser.error(f"{args.command}: not available in this build")
    except SystemExit as exc:
        if exc.code in (0, None):  # --help
            raise
        return exc.code if isinstance(exc.code, int) else 2  # a usage error, printed
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return int(args.handler(args) or 0)
    except AvlocError as err:
        print(f"avloc {args.command}: error: {bounded(str(err))}", file=sys.stderr)
        return err.exit_code
    except MemoryError:
        print(f"avloc {args.command}: error: out of memory", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except ModuleNotFoundError as err:  # a lazily imported dependency is not installed
        print(missing_package(err), file=sys.stderr)
        return 1
    except BrokenPipeError:
        # stdout closed early (e.g. piped into `head`): not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as err:  # noqa: BLE001 - a bug; the user gets one line, not a traceback
        print(f"avloc {args.command}: internal error: {type(err).__name__}: "
              f"{bounded(str(err), 200)} (a bug: please report it with the input)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
