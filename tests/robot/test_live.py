"""`live`: the run log's channels served on a local Foxglove WebSocket server; a real
WebSocket client subscribes and receives the messages the file also records."""

from __future__ import annotations

import asyncio
import json
import struct
from pathlib import Path

import pytest

from nav.samples import CompassReading, GpsFix
from robot.runlog import FG_GPS, TOPIC_COMPASS, RunLog, RunLogWriteError, read_run

websockets = pytest.importorskip("websockets")

# foxglove-sdk >= 0.2x names the v1 protocol "foxglove.sdk.v1"; older Foxglove servers
# and clients say "foxglove.websocket.v1". Offer both, as the Foxglove app does.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
TIMEOUT_S = 10.0


class Clock:
    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


async def _subscribe_and_receive(log: RunLog, clock: Clock, n: int) -> tuple[dict, list]:
    url = f"ws://127.0.0.1:{log.live_port}"
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, compression=None,
                                  open_timeout=TIMEOUT_S) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        channels: dict[str, dict] = {}
        while TOPIC_COMPASS not in channels or FG_GPS not in channels:
            msg = json.loads(await asyncio.wait_for(ws.recv(), TIMEOUT_S))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": channels[TOPIC_COMPASS]["id"]},
            {"id": 2, "channelId": channels[FG_GPS]["id"]}]}))
        # the subscription takes effect asynchronously: log until the first message arrives
        first = None
        for _ in range(int(TIMEOUT_S / 0.05)):
            log.log_compass(CompassReading(clock.t_s, -1.0))
            try:
                first = await asyncio.wait_for(ws.recv(), 0.05)
                break
            except TimeoutError:
                continue
        assert first is not None, "subscribed, but nothing arrived"
        for i in range(n):
            clock.t_s += 0.02
            log.log_compass(CompassReading(clock.t_s, i + 0.25))
        log.log_gps(GpsFix(clock.t_s, 45.5, 7.25, sigma_e_m=0.5, sigma_n_m=0.4))
        got: list[tuple[int, int, bytes]] = []
        while len([g for g in got if g[0] == 2]) < 1:
            frame = await asyncio.wait_for(ws.recv(), TIMEOUT_S)
            if isinstance(frame, bytes) and frame[0] == 0x01:  # MessageData
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                got.append((sub_id, log_time, frame[13:]))
        return channels, got


def test_live_server_serves_the_logged_channels(tmp_path: Path) -> None:
    clock = Clock()
    log = RunLog.open(tmp_path / "run", clock=clock, live=True)
    try:
        assert isinstance(log.live_port, int) and log.live_port > 0
        channels, got = asyncio.run(_subscribe_and_receive(log, clock, n=20))
    finally:
        log.close()
    assert channels[TOPIC_COMPASS]["schemaName"] == "avloc.CompassReading"
    assert channels[FG_GPS]["schemaName"] == "foxglove.LocationFix"
    assert channels[FG_GPS]["encoding"] == "protobuf"
    headings = [json.loads(d)["heading_deg"] for s, _, d in got if s == 1]
    headings = [h for h in headings if h >= 0]  # drop the probes sent before subscribing
    assert headings == [i + 0.25 for i in range(20)]
    # the file holds the same messages, with the same log times
    live_times = [t for s, t, d in got if s == 1 and json.loads(d)["heading_deg"] >= 0]
    on_file = [r for r in read_run(tmp_path / "run").records
               if r.kind == "compass" and r.value.heading_deg >= 0]
    assert [r.log_time_ns for r in on_file] == live_times


def test_live_only_without_a_file() -> None:
    clock = Clock()
    log = RunLog.open(None, clock=clock, live=True)
    try:
        _, got = asyncio.run(_subscribe_and_receive(log, clock, n=3))
    finally:
        stats = log.close()
    assert stats.bytes_written == 0
    assert len([g for g in got if g[0] == 2]) == 1


def test_a_port_in_use_is_a_clear_error(tmp_path: Path) -> None:
    first = RunLog.open(None, live=True)
    try:
        with pytest.raises(RunLogWriteError, match=f"127.0.0.1:{first.live_port}"):
            RunLog.open(tmp_path / "second", live=first.live_port)
    finally:
        first.close()
