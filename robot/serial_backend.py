"""A robot on serial ports: NMEA GPS + NMEA compass + RoboClaw, as one RobotBackend.

`SerialRobot(gps_url, compass_url, motors_url)` starts the three drivers (robot/gps.py,
robot/roboclaw_driver.py) on one clock and implements robot.interfaces.RobotBackend, so
the mission daemon drives hardware, or the HIL rig (`avloc hil`), exactly as it drives
the simulator. A GPS that also sends headings (dual antenna) can be the compass too:
give the same URL for both, or compass_url=None to take headings from the GPS port.
`clock`: time.monotonic for hardware; robot.serial_link.scaled_clock(rate) for a rig
running at `rate` x real time. `close()` stops the motors first, then the ports.
"""

from __future__ import annotations

import time
from typing import Any

from nav.samples import CompassReading, EncoderReading, GpsFix, WheelCommand
from robot.gps import NmeaReceiver
from robot.nmea_config import NmeaConfig
from robot.roboclaw_config import RoboClawConfig
from robot.roboclaw_driver import RoboClawDriver
from robot.serial_link import Clock


class SerialRobot:
    """RobotBackend over an NMEA GPS, an NMEA compass and a RoboClaw."""

    def __init__(self, gps_url: str, compass_url: str | None, motors_url: str, *,
                 gps_baud: int = 4800, compass_baud: int = 4800,
                 nmea: NmeaConfig | None = None, motors: RoboClawConfig | None = None,
                 clock: Clock = time.monotonic) -> None:
        self._clock = clock
        self.gps = NmeaReceiver(gps_url, baudrate=gps_baud, config=nmea, clock=clock)
        same = compass_url is None or compass_url == gps_url
        self.compass = self.gps if same else NmeaReceiver(compass_url, baudrate=compass_baud,
                                                          config=nmea, clock=clock)
        self.motors = RoboClawDriver(motors_url, motors, clock=clock)
        self._started: list[Any] = []

    def start(self) -> SerialRobot:
        """Open every port (InputError naming the first that fails; the others closed)."""
        try:
            for part in (self.gps, self.compass, self.motors):
                if part in self._started:
                    continue
                part.start()
                self._started.append(part)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Motors stopped first, then every port closed and every thread joined."""
        if self.motors in self._started:
            self.motors.close()
        for part in self._started:
            if part is not self.motors:
                part.stop()
        self._started.clear()

    def __enter__(self) -> SerialRobot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- RobotBackend ---------------------------------------------------------------------
    def now_s(self) -> float:
        return self._clock()

    def read_gps(self) -> list[GpsFix]:
        return self.gps.read_gps()

    def read_compass(self) -> list[CompassReading]:
        return self.compass.read_compass()

    def read_encoders(self) -> list[EncoderReading]:
        return self.motors.read_encoders()

    def command(self, cmd: WheelCommand) -> None:
        self.motors.command(cmd)

    def stop(self) -> None:
        self.motors.stop()

    def status(self) -> dict[str, Any]:
        """What the links and drivers counted (for the run log / a report)."""
        out: dict[str, Any] = {"gps": self.gps.stats, "motors": self.motors.stats}
        if self.compass is not self.gps:
            out["compass"] = self.compass.stats
        return out
