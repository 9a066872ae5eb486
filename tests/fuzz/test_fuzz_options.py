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

from tests.fuzz.conftest import count_example, fuzz_settings
from tests.fuzz.contract import run_main, violations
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
    # the newer tools
    (["run", "--sim"], "--hil"), (["run", "--sim"], "--clock-rate"),
    (["run", "--sim"], "--realtime"), (["run", "--sim"], "--seed"),
    (["run", "--sim"], "--target-east"), (["run", "--sim"], "--target-north"),
    (["replay", "r"], "--workers"),
    (["camera", "0"], "--frames"), (["camera", "0"], "--timeout"),
    (["camera", "0"], "--interval"),
    (["mavlink", "x.tlog"], "--seconds"), (["mavlink", "x.tlog"], "--timeout"),
    (["mavlink", "x.tlog"], "--baud"),
    (["hil"], "--rate"), (["hil"], "--lat"), (["hil"], "--lon"), (["hil"], "--heading"),
    (["hil"], "--target-range"), (["hil"], "--target-bearing"), (["hil"], "--target-east"),
    (["hil"], "--target-north"), (["hil"], "--duration"), (["hil"], "--seed"),
    (["hil"], "--gps-garbage"), (["hil"], "--compass-bad-checksum"), (["hil"], "--gps-drop"),
    (["hil"], "--compass-latency"), (["hil"], "--gps-dropout"), (["hil"], "--gps-jump"),
    (["hil"], "--compass-spike-rate"), (["hil"], "--unplug"),
    (["hil"], "--motors-lost-reply"), (["hil"], "--motors-bad-crc"),
    (["hil"], "--camera-stall"),
    (["nmea", "x.nmea"], "--baud"), (["nmea", "x.nmea"], "--timeout"),
    (["nmea", "x.nmea"], "--duration"), (["nmea", "x.nmea"], "--max-body"),
    (["bench", "mission"], "--seeds"), (["bench", "mission"], "--workers"),
    (["bench", "accuracy"], "--seed"),
]

NUMBERLIKE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**40), max_value=10**40).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e999", "-0", "0x10", "1_0", " 1", "1,2,3,4",
                     "1:nan", "nan:1", "1:inf", "gps:1:nan", "gps:nan:1", "1:1:nan:0",
                     "1:1:1:inf", "-1:1", "1:-1", "motors:-1:1",
                     "nan,0,1,1", "0,0,inf,1", "0,0,1e308,1e308", "3,3,1,1", "9x6", "1x1",
                     "100000x100000", "", "-", "+5", "٣", "1e-320"]),
    st.text(max_size=30))


def _walk(value: object) -> list[float]:
    if isinstance(value, dict):
        return _walk(list(value.values()))
    if isinstance(value, (list, tuple)):
        return [x for v in value for x in _walk(v)]
    return [value] if isinstance(value, (int, float)) and not isinstance(value, bool) else []


@pytest.mark.parametrize("prefix,option", OPTIONS, ids=[f"{p[0]}{o}" for p, o in OPTIONS])
def test_option(prefix, option) -> None:
    parser = build_parser(prefix)  # only this tool's module is imported

    @fuzz_settings(5, 0.1 / len(OPTIONS))
    @given(NUMBERLIKE)
    def run(text: str) -> None:
        count_example(f"options {prefix[0]} {option}")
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


# Hostile values each of these options must refuse: in this process through tools.cli.main,
# exit 2 with one line on stderr, before any work (a refused option never opens a port,
# starts a rig or runs a mission). "{d}" is a fresh directory, "{f}" a file in it.
NUMERIC_HOSTILE = ["nan", "inf", "-inf", "-1", "1e999", "1e300", "x"]
SWEEP = [
    (["run", "--sim", "--out", "{d}/r", "--hil={v}"], NUMERIC_HOSTILE + ["0"]),
    (["run", "--sim", "--out", "{d}/r", "--clock-rate={v}"], NUMERIC_HOSTILE + ["0"]),
    (["run", "--sim", "--out", "{d}/r", "--realtime={v}"], NUMERIC_HOSTILE + ["0"]),
    (["run", "--sim", "--out", "{d}/r", "--seed={v}"], NUMERIC_HOSTILE + ["1.5", "9" * 40]),
    (["run", "--sim", "--out", "{d}/r", "--target-east={v}"], ["nan", "inf", "-inf", "1e300"]),
    (["run", "--sim", "--out", "{d}/r", "--target-north={v}"], ["nan", "inf", "1e300"]),
    (["run", "--sim", "--out={v}"], ["{f}", "/proc/avloc-out", "{d}/has-log"]),
    (["replay", "{d}", "--workers={v}"], NUMERIC_HOSTILE + ["0", "1.5"]),
    (["camera", "0", "--frames={v}"], NUMERIC_HOSTILE + ["0"]),
    (["camera", "0", "--timeout={v}"], NUMERIC_HOSTILE + ["0"]),
    (["camera", "0", "--interval={v}"], NUMERIC_HOSTILE),
    (["camera", "0", "--save={v}"], ["{f}", "/proc/avloc-out"]),
    (["mavlink", "{f}", "--seconds={v}"], NUMERIC_HOSTILE),
    (["mavlink", "{f}", "--timeout={v}"], NUMERIC_HOSTILE + ["0"]),
    (["mavlink", "{f}", "--baud={v}"], NUMERIC_HOSTILE + ["0", "9" * 40]),
    (["hil", "--rate={v}"], NUMERIC_HOSTILE + ["0", "51"]),
    (["hil", "--lat={v}"], NUMERIC_HOSTILE[:3] + ["91", "-91"]),
    (["hil", "--lon={v}"], NUMERIC_HOSTILE[:3] + ["181"]),
    (["hil", "--heading={v}"], NUMERIC_HOSTILE[:3] + ["1e300"]),
    (["hil", "--target-range={v}"], NUMERIC_HOSTILE + ["0"]),
    (["hil", "--duration={v}"], NUMERIC_HOSTILE + ["0"]),  # 1e300: a traceback once
    (["hil", "--seed={v}"], NUMERIC_HOSTILE + ["1.5"]),
    (["hil", "--gps-garbage={v}"], NUMERIC_HOSTILE + ["1.5"]),
    (["hil", "--compass-latency={v}"], NUMERIC_HOSTILE),
    (["hil", "--motors-bad-crc={v}"], NUMERIC_HOSTILE + ["2"]),
    (["hil", "--compass-spike-rate={v}"], NUMERIC_HOSTILE),
    (["hil", "--gps-dropout={v}"], ["nan:1", "1:nan", "1:inf", "-1:1", "1:0", "1", "a:b"]),
    (["hil", "--camera-stall={v}"], ["inf:1", "1:-1"]),
    (["hil", "--gps-jump={v}"], ["1:1:nan:0", "1:1:0:inf", "-1:1:0:0", "1:2:3"]),
    (["hil", "--unplug={v}"], ["gps:nan:1", "gps:1:inf", "gps:1", "motors:-1:1"]),
    (["hil", "--truth-dir={v}"], ["{f}", "/proc/avloc-out"]),
    (["nmea", "{f}", "--baud={v}"], NUMERIC_HOSTILE + ["0"]),
    (["nmea", "{f}", "--timeout={v}"], NUMERIC_HOSTILE + ["0"]),
    (["nmea", "{f}", "--duration={v}"], NUMERIC_HOSTILE + ["0"]),
    (["nmea", "{f}", "--max-body={v}"], NUMERIC_HOSTILE + ["9", "5000"]),
    (["bench", "mission", "--out={v}"], ["{f}", "/proc/avloc-out"]),
    (["bench", "mission", "--seeds={v}"], NUMERIC_HOSTILE + ["0"]),
    (["bench", "mission", "--workers={v}"], NUMERIC_HOSTILE + ["0"]),
    (["bench", "accuracy", "--seed={v}"], NUMERIC_HOSTILE),
    (["bench", "accuracy", "--out={v}"], ["{f}", "/proc/avloc-out"]),
    (["bench", "io", "--out={v}"], ["{f}", "/proc/avloc-out"]),
]
SWEEP_CASES = [(argv, v) for argv, values in SWEEP for v in values]


@pytest.mark.parametrize("argv,value", SWEEP_CASES,
                         ids=[f"{' '.join(a[:2])}:{a[-1].split('=')[0]}={v[:12]}"
                              for a, v in SWEEP_CASES])
def test_hostile_option_value_is_refused_before_any_work(argv, value, tmp_path) -> None:
    (tmp_path / "f").write_bytes(b"x")
    (tmp_path / "has-log").mkdir()
    (tmp_path / "has-log" / "log.mcap").write_bytes(b"")
    fill = {"{d}": str(tmp_path), "{f}": str(tmp_path / "f")}

    def sub(text: str) -> str:
        text = text.replace("{v}", value)
        for key, path in fill.items():
            text = text.replace(key, path)
        return text

    out = run_main([sub(a) for a in argv])
    assert violations(out, expect=2) == [], (out.code, out.crash, out.stderr[-300:])
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert out.seconds < 30, out.seconds
