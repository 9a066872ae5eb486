"""Property: whatever stream of samples arrives (late, duplicated, non-finite, wild), the
filter stays finite and symmetric positive semi-definite, keeps yaw wrapped, and accounts
for every sample exactly once in its stats."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nav.ekf import NavFilter
from nav.nav_config import nav_config_from
from nav.odometry import step_from_wheels
from nav.samples import CompassReading, PoseEstimate
from tests.nav.nav_scenario import PARAMS

VALUES = st.one_of(st.floats(-50.0, 50.0), st.sampled_from([math.nan, math.inf, -math.inf]))
EVENTS = st.lists(st.tuples(st.sampled_from(["compass", "odometry", "gps", "predict"]),
                            st.floats(-0.3, 0.6), VALUES, VALUES), min_size=1, max_size=80)
CONFIG = nav_config_from({}).ekf


@settings(max_examples=60, deadline=None)
@given(EVENTS, st.booleans())
def test_any_sample_stream_keeps_the_filter_sane(events, with_initial: bool) -> None:
    initial = PoseEstimate(0.0, 1.0, 2.0, 0.5, np.diag([1.0, 1.0, 0.1])) if with_initial \
        else None
    f = NavFilter(CONFIG, initial)
    calls = {"compass": 0, "odometry": 0, "gps": 0}
    t = 0.0
    for sensor, dt, a, b in events:
        t += dt
        if sensor == "predict":
            f.predict_to(t)
            continue
        calls[sensor] += 1
        if sensor == "compass":
            decision = f.update_compass(CompassReading(t, a * 7.0))
        elif sensor == "gps":
            decision = f.update_gps(a, b, t, 0.5, 0.5)
        else:  # wheel travels up to +-0.5 m in 20 ms: wild, or not finite at all
            step = step_from_wheels(PARAMS, 0.01 * a, 0.01 * b, t, 0.02)
            decision = f.update_odometry(step)
        assert decision.sensor == sensor
        assert decision.accepted or decision.reason != "accepted"
        x, p = f.state, f.covariance
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(p))
        np.testing.assert_allclose(p, p.T, atol=1e-9 * (1.0 + np.abs(p).max()))
        assert np.linalg.eigvalsh(p).min() >= -1e-6 * (1.0 + np.abs(p).max())
        assert -math.pi < f.pose().yaw_rad <= math.pi
    stats = f.stats
    for sensor, n in calls.items():
        assert stats[sensor]["accepted"] + stats[sensor]["rejected"] == n
