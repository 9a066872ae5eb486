"""Fuzz every numeric and output option of locate/detect/calibrate/bench at parse time:
any text either parses to a finite value in its range or is refused on one line, exit 2,
before any work is done (parsing only: nothing runs)."""

from __future__ import annotations

import contextlib
import io
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import fuzz_settings
from tools.cli import build_parser

# (argv prefix, option): the option's value is the fuzzed text.
OPTIONS = [
    (["detect", "x.png"], "--roi"), (["detect", "x.png"], "--expected-diameter"),
    (["calibrate", "chessboard", "x.png", "--pattern", "9x6", "--square-m", "0.02"],
     "--max-rms-px"),
    (["calibrate", "chessboard", "x.png", "--pattern", "9x6", "--square-m", "0.02"],
     "--subpix-window"),
    (["calibrate", "chessboard", "x.png", "--pattern", "9x6", "--square-m", "0.02"],
     "--pixel-pitch-um"),
    (["calibrate", "chessboard", "x.png", "--pattern", "9x6", "--square-m", "0.02"],
     "--min-images"),
    (["calibrate", "chessboard", "x.png", "--square-m", "0.02"], "--pattern"),
    (["calibrate", "focal", "--distance-m", "20"], "--size-m"),
    (["calibrate", "focal", "--size-m", "1", "--distance-m", "20"], "--sigma-px"),
    (["calibrate", "focal", "--size-m", "1", "--distance-m", "20"], "--size-px"),
    (["calibrate", "dlt", "p.csv"], "--max-rms-px"),
    (["calibrate", "dlt", "p.csv"], "--robot-heading-deg"),
    (["calibrate", "dlt", "p.csv"], "--sigma-robot-position-m"),
    (["bench", "locate"], "--seed"), (["bench", "vision"], "--frames"),
    (["bench", "vision"], "--negatives"), (["bench", "nav"], "--nees-runs"),
]

NUMBERLIKE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**40), max_value=10**40).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e999", "-0", "0x10", "1_0", " 1", "1,2,3,4",
                     "nan,0,1,1", "0,0,inf,1", "0,0,1e308,1e308", "3,3,1,1", "9x6", "1x1",
                     "100000x100000", "", "-", "+5", "٣", "1e-320"]),
    st.text(max_size=30))


def _walk(value: object) -> list[float]:
    if isinstance(value, (list, tuple)):
        return [x for v in value for x in _walk(v)]
    return [value] if isinstance(value, (int, float)) and not isinstance(value, bool) else []


@pytest.mark.parametrize("prefix,option", OPTIONS, ids=[f"{p[0]}{o}" for p, o in OPTIONS])
def test_option(prefix, option) -> None:
    parser = build_parser()

    @fuzz_settings(40, 0.1 / len(OPTIONS))
    @given(NUMBERLIKE)
    def run(text: str) -> None:
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                args = parser.parse_args([*prefix, f"{option}={text}"])
            except SystemExit as exc:
                assert exc.code == 2
                lines = err.getvalue().splitlines()
                assert len(lines) == 1 and len(lines[0]) <= 400, lines
                return
        dest = option.lstrip("-").replace("-", "_")
        for number in _walk(getattr(args, dest)):
            assert math.isfinite(number), (option, text)

    run()
