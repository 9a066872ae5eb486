"""Schema of the RoboClaw motor driver (robot/roboclaw_driver.py).

Which motor channel is the left wheel, the sign of each encoder and motor, and the duty
that means full speed depend on how the robot is wired: they are configuration.
"""

from __future__ import annotations

from typing import Literal

import pydantic
from pydantic import Field

from config.errors import STRICT_CONFIG
from robot.roboclaw import DEFAULT_ADDRESS, DUTY_MAX

_STRICT = pydantic.ConfigDict(**STRICT_CONFIG, frozen=True)


class RoboClawConfig(pydantic.BaseModel):
    model_config = _STRICT

    baudrate: int = Field(38400, gt=0)
    address: int = Field(DEFAULT_ADDRESS, ge=0x80, le=0x87)
    left_motor: Literal["M1", "M2"] = "M1"
    # +1 or -1: a motor wired backwards, an encoder counting down when the wheel goes forward.
    left_motor_sign: Literal[-1, 1] = 1
    right_motor_sign: Literal[-1, 1] = 1
    left_encoder_sign: Literal[-1, 1] = 1
    right_encoder_sign: Literal[-1, 1] = 1
    full_speed_duty: int = Field(DUTY_MAX, gt=0, le=DUTY_MAX)  # effort 1.0
    timeout_s: float = Field(0.05, gt=0.0, le=5.0)   # per request
    retries: int = Field(2, ge=0, le=10)            # extra attempts per request
    # start() asks the controller its version until it answers or this long has passed.
    # A controller answers in ms; what delays the first reply is the host: the drivers'
    # threads short of CPU went 0.3-0.57 s without a byte with nothing wrong (the rig at
    # load 6-20, README), longer than one request's 3 attempts (~0.19 s). 1 s outlasts
    # that; a wrong port is still named within 1.2 s.
    probe_s: float = Field(1.0, gt=0.0, le=30.0)
    fail_stop_after: int = Field(2, ge=1, le=100)   # consecutive failed requests
    watchdog_s: float = Field(0.5, gt=0.0)          # zero duty without a command for this long
    poll_hz: float = Field(50.0, gt=0.0, le=500.0)  # encoder reads (and duty refresh)
