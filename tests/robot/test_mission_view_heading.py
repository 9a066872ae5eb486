"""The mission daemon's view headings against Monte Carlo of the simulated robot.

Each view's heading sigma is the EKF's (its clone at the capture, plus the settled
window's offset: robot.mission_core.joint_view_covariance). Until nav/odometry.py's slip
became a fraction of the travel (3043158), the random walk in distance took a wheel
creeping to a stop after the turn to face the target as ~0.3 deg of heading noise a step:
view 2 reported 0.42-0.44 deg against ~0.17 deg actual (z sd 0.33-0.46 over ~535 missions
a distance), which made the 20-30 m ellipses' major axis ~12 % long.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from robot.mission import DiscardSink, Mission
from robot.mission_sim import build_sim
from tools.run import load_settings, with_overrides


def _view_heading_z(seed: int, distance_m: float) -> list[float]:
    """(heading error / reported sigma) of each view of one closed-loop mission."""
    settings = with_overrides(load_settings(), [
        f"sim.seed={seed}", "mission.mode=closed_loop", "mission.simulation.target_east_m=0.0",
        f"mission.simulation.target_north_m={distance_m}", "mission.report.plot=false",
        "mission.report.annotate=false"])
    rig = build_sim(settings)
    truth = []
    capture = rig.camera.capture

    def capture_with_truth(timeout_s: float = 5.0):
        truth.append(rig.robot.truth.heading_deg)  # the robot stands still through a capture
        return capture(timeout_s)

    rig.camera.capture = capture_with_truth  # type: ignore[method-assign]
    outcome = Mission(settings, rig.robot, rig.camera, rig.pacer, sink=DiscardSink()).run()
    return [math.remainder(v.heading_deg - truth[v.index], 360.0) / v.sigma_heading_deg
            for v in outcome.core.views]


@pytest.mark.slow
def test_view_2_heading_sigma_holds_its_error_and_is_not_twice_it() -> None:
    # 30 missions at 20.07 m (seeds the benchmarks do not use). Measured on 136 missions
    # a distance (seeds 600000+/700000+): view 2's z sd 0.71-0.77; here NEES 0.58: still
    # conservative (the filter's odometry noise is set for bumpy grass, the simulator's
    # default terrain is mown grass), inside the 99.9 % band at this n; the old model's
    # NEES here is 0.173 (band 0.36-2.07 at n 30).
    z2 = np.array([z[1] for k in range(30) if len(z := _view_heading_z(910_000 + k, 20.07)) > 1])
    n = len(z2)
    assert n >= 27
    low, high = chi2.ppf([0.0005, 0.9995], n) / n
    nees = float(np.mean(z2 ** 2))
    assert low <= nees <= high, (nees, low, high)
