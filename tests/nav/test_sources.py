"""The three navigation sources behind one interface, fed raw samples as drivers give them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from nav.ekf import GateDecision
from nav.frames import heading_deg_to_yaw_rad, wrap_heading_deg
from nav.geodesy import LocalEnuFrame
from nav.nav_config import nav_config_from
from nav.samples import CompassReading, EncoderReading, GpsFix, PoseEstimate
from nav.sources import DeadReckoningSource, EkfSource, GpsCompassSource, make_source
from tests.nav.nav_scenario import PARAMS, drive

DECLINATION_DEG = 4.0
FRAME = LocalEnuFrame.at(52.0, 13.0)  # 2 deg west of the zone-33 meridian: convergence -1.6


def _config(source: str):
    return nav_config_from({"source": source, "ekf": {
        "declination_deg": DECLINATION_DEG, "gps": {"bias_variance_fraction": 0.0},
        "process": {"sigma_heading_jerk_rad_s3": 0.05, "sigma_path_jerk_m_s3": 0.3}}})


def _raw_samples(seed: int, duration_s: float):
    """Encoder counts, magnetic compass and lat/lon fixes from the synthetic drive."""
    scenario = drive(seed=seed, duration_s=duration_s)
    c_m = PARAMS.metres_per_count
    half_track = 0.5 * PARAMS.track_width_m
    left = right = 0.0
    out = [(0.0, EncoderReading(0.0, 0, 0), None)]
    for s in scenario.samples:
        left += s.step.d_center_m - half_track * s.step.d_theta_rad
        right += s.step.d_center_m + half_track * s.step.d_theta_rad
        items = [EncoderReading(s.t_s, round(left / c_m) % (1 << 32),
                                round(right / c_m) % (1 << 32))]
        if s.compass is not None:
            # The scenario's compass is a grid heading: make it a magnetic reading.
            magnetic = wrap_heading_deg(s.compass.heading_deg + FRAME.convergence_deg
                                        - DECLINATION_DEG)
            items.append(CompassReading(s.t_s, float(magnetic)))
        if s.gps is not None:
            lat, lon = FRAME.to_latlon(s.gps[0], s.gps[1])
            items.append(GpsFix(s.t_s, lat, lon, quality=2, sigma_e_m=s.gps[2],
                                sigma_n_m=s.gps[3]))
        out.extend((s.t_s, item, s.truth) for item in items)
    return out


def _start() -> PoseEstimate:
    return PoseEstimate(0.0, 0.0, 0.0, 0.3, np.diag([0.3 ** 2, 0.3 ** 2, math.radians(2) ** 2]))


def _run(source, samples):
    errors = []
    for _, sample, truth in samples:
        decision = source.add(sample)
        assert decision is None or isinstance(decision, GateDecision)
        pose = source.pose()
        if truth is not None and pose is not None and isinstance(sample, GpsFix):
            errors.append((math.hypot(pose.x_m - truth[0], pose.y_m - truth[1]),
                           abs(math.remainder(pose.yaw_rad - truth[2], 2 * math.pi))))
    return np.array(errors)


@pytest.mark.parametrize("name, cls", [("encoders", DeadReckoningSource),
                                       ("gps_compass", GpsCompassSource), ("ekf", EkfSource)])
def test_make_source_picks_the_configured_one(name, cls) -> None:
    source = make_source(_config(name), FRAME, _start())
    assert isinstance(source, cls) and source.name == name


def test_all_three_sources_track_and_the_ekf_is_best() -> None:
    samples = _raw_samples(seed=31, duration_s=30.0)
    rms = {}
    sources = {}
    for name in ("encoders", "gps_compass", "ekf"):
        sources[name] = make_source(_config(name), FRAME, _start())
        errors = _run(sources[name], samples)
        rms[name] = np.sqrt(np.mean(errors ** 2, axis=0))
    assert rms["gps_compass"][0] == pytest.approx(math.hypot(0.44, 0.38), rel=0.25)
    assert math.degrees(rms["gps_compass"][1]) == pytest.approx(0.25, rel=0.3)
    assert rms["ekf"][0] < 0.5 * rms["gps_compass"][0]
    assert rms["ekf"][1] < rms["gps_compass"][1]
    # Dead reckoning drifts, but inside its own growing covariance.
    assert rms["encoders"][0] > rms["ekf"][0]
    pose, truth = sources["encoders"].pose(), samples[-1][2]
    err = np.array([pose.x_m - truth[0], pose.y_m - truth[1]])
    assert err @ np.linalg.solve(pose.covariance[:2, :2], err) < chi2.ppf(0.999, 2)


def test_ekf_source_places_the_frame_at_the_first_fix() -> None:
    samples = _raw_samples(seed=32, duration_s=5.0)
    source = make_source(_config("ekf"))  # no frame, no initial pose
    assert source.pose() is None
    for _, sample, _ in samples:
        source.add(sample)
    assert source.frame is not None and source.frame.zone == FRAME.zone
    assert source.filter.convergence_deg == pytest.approx(source.frame.convergence_deg)
    pose = source.pose(t_s=5.5)  # predicts ahead to the asked time
    assert pose is not None and pose.t_s == 5.5
    truth = samples[-1][2]
    x0, y0 = source.frame.to_local(*FRAME.to_latlon(0.0, 0.0))  # frame offset of the origin
    assert math.hypot(pose.x_m - x0 - truth[0], pose.y_m - y0 - truth[1]) < 1.0


def test_gps_compass_source_is_the_last_fix_and_grid_heading() -> None:
    source = make_source(_config("gps_compass"), FRAME)
    assert source.pose() is None
    lat, lon = FRAME.to_latlon(3.0, 4.0)
    source.add(GpsFix(1.0, lat, lon, quality=1, hdop=1.0))
    magnetic = 90.0 + FRAME.convergence_deg - DECLINATION_DEG  # grid East
    source.add(CompassReading(1.1, magnetic))
    pose = source.pose()
    assert (pose.x_m, pose.y_m) == pytest.approx((3.0, 4.0), abs=1e-6)
    assert pose.yaw_rad == pytest.approx(heading_deg_to_yaw_rad(90.0), abs=1e-9)
    sigma = 1.8 / math.sqrt(2.0)  # HDOP x UERE(quality 1)
    assert pose.covariance[0, 0] == pytest.approx(sigma ** 2)
    assert source.add(GpsFix(0.5, lat, lon)).reason == "out_of_order"
    assert source.add(CompassReading(2.0, math.nan)).reason == "non_finite"
    assert source.add(GpsFix(2.0, lat, lon, quality=0)).reason == "no_fix"
    stats = source.stats
    assert stats["gps"]["rejected"] == 2 and stats["compass"]["rejected"] == 1


def test_encoder_source_counts_bad_readings_and_ignores_other_sensors() -> None:
    source = make_source(_config("encoders"), FRAME, _start())
    assert source.add(EncoderReading(0.0, 0, 0)).accepted  # baseline
    assert source.add(GpsFix(0.1, 52.0, 13.0)) is None
    assert source.add(CompassReading(0.1, 10.0)) is None
    assert not source.add(EncoderReading(math.nan, 10, 10)).accepted
    assert not source.add(EncoderReading(0.0, 10, 10)).accepted  # duplicate time
    d = source.add(EncoderReading(0.1, 1000, 1000))
    assert d.accepted
    pose = source.pose()
    assert pose.x_m == pytest.approx(1000 * PARAMS.metres_per_count * math.cos(0.3))
    assert source.stats["encoders"]["rejected"] == 2
    with pytest.raises(TypeError):
        source.add("not a sample")


def test_gps_compass_pose_ages_with_its_last_fix_while_the_compass_goes_on() -> None:
    """A GPS dropout must make the unfiltered pose stale, so the controller stops instead of
    driving blind on a frozen position that fresh compass readings would make look new."""
    source = make_source(_config("gps_compass"), FRAME)
    lat, lon = FRAME.to_latlon(3.0, 4.0)
    source.add(GpsFix(1.0, lat, lon, quality=1, hdop=1.0))
    for k in range(1, 101):  # 10 s of compass at 10 Hz, no fix
        source.add(CompassReading(1.0 + 0.1 * k, 45.0))
    assert source.pose().t_s == pytest.approx(1.0)
