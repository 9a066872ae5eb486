"""`locate` with a joint pose covariance and apparent diameters (the fused estimator), and
the Cramér–Rao bound it reports beside every covariance; covariances checked by Monte
Carlo."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from config.errors import DegenerateGeometryError, InputError
from vision.camera import CameraModel
from vision.crlb import independent_pose_covariance
from vision.locate import locate_data, synthetic_problem
from vision.pose import CameraMount
from vision.uncertainty import CHI2_95_2DOF

CAMERA = CameraModel(fx=968.0, fy=968.0, cx=319.5, cy=239.5, width=640, height=480)
MOUNT = CameraMount(up_m=1.5)
TARGET = np.array([1.0, 20.0, 0.5])
VIEWS = ((0.0, 0.0, 2.0), (4.0, 0.0, -8.0))


def _truth() -> tuple[dict, np.ndarray]:
    data = synthetic_problem(CAMERA, TARGET, VIEWS, mount=MOUNT)
    origin = np.array([data["views"][0]["easting"], data["views"][0]["northing"], 0.0])
    return data, origin


def _noisy(data: dict, rng: np.random.Generator, pose_cov: np.ndarray, sigma_px: float,
           diameters: list[float] | None, sigma_d: float) -> dict:
    out = copy.deepcopy(data)
    dq = rng.multivariate_normal(np.zeros(len(pose_cov)), pose_cov)
    for i, v in enumerate(out["views"]):
        v["easting"] += float(dq[3 * i])
        v["northing"] += float(dq[3 * i + 1])
        v["heading_deg"] += float(dq[3 * i + 2])
        v["pixel"] = [p + float(rng.normal(0.0, sigma_px)) for p in v["pixel"]]
        if diameters is not None:
            v["diameter_px"] = diameters[i] + float(rng.normal(0.0, sigma_d))
    out["pose_covariance"] = pose_cov.tolist()
    out["sigma"]["pixel"] = sigma_px
    if diameters is not None:
        out["target_diameter_m"] = 1.0
        out["sigma"]["diameter_px"] = sigma_d
    return out


def _diameters(data: dict) -> list[float]:
    from vision.pose import camera_pose

    out = []
    for v in VIEWS:
        depth = camera_pose(v[0], v[1], v[2], MOUNT).to_camera(TARGET[None])[0][2]
        out.append(CAMERA.fx * 1.0 / depth)
    return out


def _batch_inputs(problems: list[dict], origin: np.ndarray, sized: bool
                  ) -> tuple[np.ndarray, np.ndarray]:
    image, nuisance = [], []
    for prob in problems:
        v = prob["views"]
        img = [c for view in v for c in view["pixel"]]
        if sized:
            img += [view["diameter_px"] for view in v]
        image.append(img)
        nuisance.append([c for view in v for c in (view["easting"] - origin[0],
                                                    view["northing"] - origin[1],
                                                    view["heading_deg"])])
    return np.asarray(image), np.asarray(nuisance)


@pytest.mark.parametrize("sized", [False, True])
def test_fused_covariance_holds_the_truth(sized: bool) -> None:
    """GPS errors of two fixes strongly correlated (a shared bias, correlation 0.9), a
    relative heading from the filter (0.95), 0.5 px; with and without 0.3 px diameters.
    `locate` gives the batch fused estimate (checked on a few problems), whose 95 %
    ellipse holds the truth ~95 % of the time over 2000 trials; ignoring the correlation
    (diagonal priors) on the same trials is much less accurate."""
    from vision import crlb as cr

    data, origin = _truth()
    pose_cov = independent_pose_covariance(0.5, 0.25, 2, 0.9, 0.95)
    rng = np.random.default_rng(11)
    diam = _diameters(data) if sized else None
    problems = [_noisy(data, rng, pose_cov, 0.5, diam, 0.3) for _ in range(2000)]
    image, nuisance = _batch_inputs(problems, origin, sized)
    model = cr.ViewModel(CAMERA, MOUNT, 2, with_diameter=(sized, sized),
                         target_diameter_m=1.0 if sized else None)
    noise = cr.Noise(np.full(2, 0.5), pose_cov, np.full(2, 0.3) if sized else None)
    start = np.tile(TARGET + 0.3, (len(problems), 1))
    sol = cr.fused_solve(model, noise, image, nuisance, start)
    for k in range(3):
        res = locate_data(problems[k])
        assert res.estimator == "fused" and res.crlb_enu is not None
        np.testing.assert_allclose([res.easting - origin[0], res.northing - origin[1], res.up],
                                   sol.point[k], atol=1e-5)
        np.testing.assert_allclose(res.covariance_enu, sol.point_covariance[k], rtol=1e-5,
                                   atol=1e-10)
    err = sol.point[:, :2] - TARGET[:2]
    cov = sol.point_covariance[:, :2, :2]
    d2 = np.einsum("mi,mij,mj->m", err, np.linalg.inv(cov), err)
    coverage = float(np.mean(d2 <= CHI2_95_2DOF))
    assert 0.93 <= coverage <= 0.97, coverage
    # Ignoring the cross terms (diagonal priors) on the same trials: the range sigma from
    # the robot's own position (where the shared bias cancels) is far too large.
    diag = cr.Noise(np.full(2, 0.5), np.diag(np.diag(pose_cov)), noise.sigma_diameter_px)
    naive = cr.fused_solve(model, diag, image, nuisance, start)

    def range_sigma(s: cr.FusedSolution) -> np.ndarray:
        th = s.theta[0]
        h = model.steps()
        rows = np.vstack((th + np.diag(h), th - np.diag(h)))
        centers = model.camera_geometry(rows)[0][:, 0]
        r = np.linalg.norm(rows[:, :3] - centers, axis=1)
        jac = (r[:len(h)] - r[len(h):]) / (2 * h)
        return float(np.sqrt(jac @ s.covariance[0] @ jac))

    centers = model.camera_geometry(sol.theta)[0][:, 0]
    true_range = np.linalg.norm(TARGET - model.camera_geometry(
        cr.theta_from(TARGET, [list(v) for v in VIEWS])[None])[0][0, 0])
    r_err = np.linalg.norm(sol.point - centers, axis=1) - true_range
    assert range_sigma(sol) == pytest.approx(np.std(r_err), rel=0.1)
    assert range_sigma(naive) > (1.0 if sized else 2.0) * range_sigma(sol)


def test_crlb_is_reported_and_bounds_the_plain_covariance() -> None:
    data = synthetic_problem(CAMERA, TARGET, VIEWS, mount=MOUNT)
    res = locate_data(data)
    out = res.to_dict()
    assert out["estimator"] == "reprojection"
    bound = np.asarray(out["crlb_enu"])
    assert bound.shape == (3, 3)
    # The reprojection estimator is not more precise than the bound (first order).
    assert np.trace(bound[:2, :2]) <= np.trace(res.covariance_enu[:2, :2]) * 1.001


def test_diameters_locate_parallel_rays() -> None:
    """Rays too close to parallel for triangulation: the diameters still locate it."""
    data = synthetic_problem(CAMERA, (0.0, 40.0, 0.5), ((0.0, 0.0, 0.0), (0.2, 0.0, 0.0)),
                             mount=MOUNT)
    with pytest.raises(DegenerateGeometryError):
        locate_data(data)
    data["target_diameter_m"] = 1.0
    data["sigma"]["diameter_px"] = 0.3
    for v in data["views"]:
        v["diameter_px"] = CAMERA.fx / 40.0
    res = locate_data(data)
    assert res.estimator == "fused"
    assert res.ranges_m[0] == pytest.approx(np.hypot(40.0, 1.0), abs=0.05)
    assert res.range_sigma_m[0] < 1.5


@pytest.mark.parametrize(("change", "message"), [
    ({"pose_covariance": [[1.0, 0.0], [0.0, 1.0]]}, "pose_covariance: need 6x6"),
    ({"pose_covariance": (np.eye(6) * -1.0).tolist()}, "positive semi-definite"),
    ({"pose_covariance": (np.eye(6) + np.triu(np.ones((6, 6)), 1)).tolist()}, "symmetric"),
    ({"views[0].diameter_px": 20.0}, "needs target_diameter_m"),
    ({"views[0].diameter_px": 20.0, "target_diameter_m": 1.0}, "needs a sigma"),
    ({"views[0].diameter_px": "20"}, "diameter_px"),
])
def test_new_fields_are_validated(change: dict, message: str) -> None:
    data = synthetic_problem(CAMERA, TARGET, VIEWS, mount=MOUNT)
    for key, value in change.items():
        if key.startswith("views[0]."):
            data["views"][0][key.split(".", 1)[1]] = value
        else:
            data[key] = value
    with pytest.raises(InputError, match=message.replace("[", r"\[")):
        locate_data(data)
