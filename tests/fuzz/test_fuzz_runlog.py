"""Fuzz the run-log reader (robot/runlog.py: read_run, RunReader) and `avloc replay` on
damaged logs: truncated anywhere, bits flipped, bytes inserted, overwritten with garbage,
a garbage file, an MCAP magic followed by garbage.

The contract: `read_run` never raises on a log that exists; what it yields is a prefix of
what the intact log holds (damage never invents or alters a record); the damage is a
RunLogError whose message is one bounded line "FILE: byte N: what" with N inside the
file. `avloc replay` on such a log exits 0 (with a warning when the log was damaged), 1
only with its "did not reproduce" line, or 2 with a line naming the file and the byte
offset; never a traceback.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from config.errors import MAX_MESSAGE_CHARS
from robot.runlog import LOG_NAME, RunLogError, RunReader, read_run
from tests.fuzz.conftest import fuzz_settings
from tests.fuzz.contract import run_main, violations
from tests.fuzz.strategies import bytes_mutation
from tests.robot.test_runlog import write_everything

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "tests" / "data" / "reference_run"
MAGIC = b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list]:
    """A small log of every kind of record (tests/robot/test_runlog.py's writer), its
    bytes and what it reads back as."""
    run_dir = tmp_path_factory.mktemp("runlog") / "run"
    _, log = write_everything(run_dir, n=20)
    log.close()
    data = (run_dir / LOG_NAME).read_bytes()
    contents = read_run(run_dir)
    assert contents.damage is None and contents.records
    return data, _keys(contents.records)


def _keys(records: list) -> list[tuple]:
    return [(r.kind, r.log_time_ns, repr(r.value)) for r in records]


def damaged(data: bytes) -> st.SearchStrategy[bytes]:
    n = len(data)

    @st.composite
    def overwrite(draw: st.DrawFn) -> bytes:
        at = draw(st.integers(0, n - 1))
        junk = draw(st.binary(min_size=1, max_size=256))
        return data[:at] + junk + data[at + len(junk):]

    return st.one_of(bytes_mutation(data), bytes_mutation(data), overwrite(),
                     st.binary(max_size=200), st.binary(max_size=200).map(MAGIC.__add__),
                     st.integers(0, n).map(lambda k: data[:k]))


def check_read(path: Path, size: int, intact: list[tuple]) -> None:
    contents = read_run(path)
    got = _keys(contents.records)
    assert got == intact[:len(got)], "damage altered or invented a record"
    damage = contents.damage
    if damage is None:
        assert got == intact
        return
    assert isinstance(damage, RunLogError)
    message = str(damage)
    assert "\n" not in message and len(message) <= MAX_MESSAGE_CHARS, message
    assert message.startswith(f"{path}: byte {damage.offset_bytes}: "), message
    assert 0 <= damage.offset_bytes <= size, (damage.offset_bytes, size)


@fuzz_settings(15, 0.02)
@given(st.data())
def test_damaged_log_reads_what_is_intact(small_log, tmp_path_factory, data) -> None:
    original, intact = small_log
    blob = data.draw(damaged(original))
    path = tmp_path_factory.mktemp("damaged") / LOG_NAME
    path.write_bytes(blob)
    check_read(path, len(blob), intact)


@fuzz_settings(8, 0.005)
@given(st.data())
def test_streaming_reader_stops_at_the_damage(small_log, tmp_path_factory, data) -> None:
    """RunReader with a kinds filter yields a prefix of the same kinds."""
    original, intact = small_log
    blob = data.draw(damaged(original))
    path = tmp_path_factory.mktemp("damaged") / LOG_NAME
    path.write_bytes(blob)
    kinds = data.draw(st.sets(st.sampled_from(["gps", "compass", "encoders", "capture",
                                               "pose", "detection", "locate", "state"])))
    reader = RunReader(path, kinds=sorted(kinds))
    got = _keys(list(reader))
    want = [k for k in intact if k[0] in kinds]
    assert got == want[:len(got)]
    assert reader.damage is None or isinstance(reader.damage, RunLogError)


REPLAY_LINE = re.compile(r"byte \d+")


@fuzz_settings(1, 0.0001)
@given(st.data())
def test_replay_cli_on_a_damaged_reference_run(tmp_path_factory, data) -> None:
    """`avloc replay` on the reference run with its log damaged (in this process)."""
    original = (REFERENCE / LOG_NAME).read_bytes()
    blob = data.draw(st.one_of(st.integers(0, len(original)).map(lambda k: original[:k]),
                               bytes_mutation(original), st.binary(max_size=64)))
    run_dir = tmp_path_factory.mktemp("replay") / "run"
    shutil.copytree(REFERENCE, run_dir)
    (run_dir / LOG_NAME).write_bytes(blob)
    out = run_main(["replay", str(run_dir), "--json"])
    assert out.code in (0, 1, 2), (out.code, out.crash, out.stderr[-400:])
    assert violations(out, json_out=out.code == 0 or bool(out.stdout.strip())) == [] or (
        out.code == 1 and "did not reproduce" in out.stderr), (out.crash, out.stderr[-400:])
    if out.code == 2:
        assert str(run_dir) in out.stderr and REPLAY_LINE.search(out.stderr), out.stderr
    if out.code == 0 and blob != original:
        assert "warning" in out.stderr and REPLAY_LINE.search(out.stderr), out.stderr


@pytest.mark.parametrize("blob", [b"", b"garbage", MAGIC, MAGIC + b"\x01" * 40],
                         ids=["empty", "garbage", "magic-only", "magic-garbage"])
def test_replay_cli_on_a_log_that_is_no_log(tmp_path: Path, blob: bytes) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / LOG_NAME).write_bytes(blob)
    out = run_main(["replay", str(run_dir)])
    assert violations(out, expect=2) == [], out.stderr
    assert str(run_dir) in out.stderr and REPLAY_LINE.search(out.stderr), out.stderr
