"""Polling for the robot tests: driver threads deliver asynchronously, so a test waits
(bounded) for the condition it then asserts."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(pred: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    """True as soon as `pred()` holds, else its value at the timeout."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()
