"""The thesis's Appendix A.2 (Error_Propagation.m) reproduced, then done right.

Where the thesis's frame handling differs from DESIGN.md's
-----------------------------------------------------------
Error_Propagation.m builds the relative pose of the two views as

    R = rotation about the camera y axis by beta = Heading2 - Heading1,
    T = [tx, 0, tz] with tx = Easting2 - Easting1, tz = Northing2 - Northing1,

and solves z_l R m_l - z_r m_r = T (A\\B with B = -T and the depths negated), i.e.
X_r = R X_l - T. The rotation is right: with DESIGN.md's frames (camera x right, y down,
z forward; heading clockwise from north) R_2^T R_1 for headings h1, h2 is exactly
[[cos b, 0, -sin b], [0, 1, 0], [sin b, 0, cos b]] with b = h2 - h1. The translation is
not: T must be the baseline expressed in camera 2's frame, T = R_2^T (C_2 - C_1), i.e.
tx = dE cos h2 - dN sin h2 (camera right) and tz = dE sin h2 + dN cos h2 (camera
forward). Using dE and dN directly treats the camera as if it faced grid north (h2 = 0);
at the experiment's headings of ~140 deg the baseline is turned by ~144 deg, so the
thesis's camera 2 sits right of and behind camera 1 where the GPS put it left and ahead.
Read with DESIGN.md's frames, the recorded data give rays that diverge (the target
"behind" the cameras; `test_thesis_data_in_design_frames_is_degenerate`); the thesis's
6.16 m comes from its frame reading. The tests below therefore reproduce the thesis's
arithmetic as printed (including the slip), then rebuild, in DESIGN.md's world frame,
the geometry the thesis's equations describe (camera 2 at C_1 + R_2 [tx, 0, tz]) and
show that avloc gives the same range there and a correct first-order sigma.

The slip: `delta_Zrbeta = (Zr_error3 - Zr3)/delta_tx` divides the heading difference by
the GPS step (2 m) instead of the heading step (1 deg = 0.01745 rad), so U_zr's heading
term is (delta Zr) * delta_beta / delta_tx, 0.87 % of its true value: Table 6.3's sigmas
are in effect GPS-only. (Eq. 6.4 is also a forward difference with a step of one full
uncertainty, which on this near-degenerate geometry is far from the derivative.)
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from config.errors import DegenerateGeometryError
from nav.frames import rotation_world_camera
from vision import uncertainty as unc
from vision.locate import locate_data
from vision.triangulate import two_view_depths

SEED = Path(__file__).resolve().parents[2] / ".." / "shared" / "seeds"


def _matlab_source() -> str:
    files = sorted(SEED.glob("004_*.txt")) if SEED.is_dir() else []
    if not files:
        pytest.skip(f"thesis text not found under {SEED} (shared seeds absent)")
    text = files[0].read_text(encoding="utf-8")
    start = text.find("Error\\_Propagation.m")
    if start < 0:
        pytest.skip("Appendix A.2 (Error_Propagation.m) not found in the thesis text")
    return text[start:]


def _constants(src: str) -> dict[str, float]:
    """Every `name = <numeric expression>;` assignment of the MATLAB listing."""
    out: dict[str, float] = {}
    for name, expr in re.findall(r"^\s*(\w+)\s*=\s*([-+0-9.eE*^/() pi]+);", src, re.M):
        py = expr.replace("^", "**").replace("pi", "math.pi")
        out.setdefault(name, float(eval(py, {"math": math, "__builtins__": {}})))
    return out


@pytest.fixture(scope="module")
def thesis() -> dict[str, float]:
    src = _matlab_source()
    assert "delta_Zrbeta = (Zr_error3 - Zr3)/delta_tx" in src      # the slip, as printed
    c = _constants(src)
    for name in ("rx", "ry", "f", "ps", "Easting1", "Northing1", "Heading1", "px1", "py1",
                 "Easting2", "Northing2", "Heading2", "px2", "py2", "delta_tx", "delta_tz",
                 "delta_beta"):
        assert name in c, name
    return c


def _normalised(c: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """m = [x/f, y/f, 1] with x = (px - rx/2) ps, as the listing computes it."""
    m1 = np.array([(c["px1"] - c["rx"] / 2) * c["ps"] / c["f"],
                   (c["py1"] - c["ry"] / 2) * c["ps"] / c["f"], 1.0])
    m2 = np.array([(c["px2"] - c["rx"] / 2) * c["ps"] / c["f"],
                   (c["py2"] - c["ry"] / 2) * c["ps"] / c["f"], 1.0])
    return m1, m2


def _thesis_zr(c: dict[str, float], tx: float, tz: float, beta: float) -> tuple[float, float]:
    """(zl, zr) exactly as the listing: A = [R m1, -m2], B = -T, distance = A\\B."""
    m1, m2 = _normalised(c)
    r = np.array([[math.cos(beta), 0, -math.sin(beta)], [0, 1, 0],
                  [math.sin(beta), 0, math.cos(beta)]])
    a = np.column_stack((r @ m1, -m2))
    d, *_ = np.linalg.lstsq(a, -np.array([tx, 0.0, tz]), rcond=None)
    return -d[0], -d[1]


def _nominal(c: dict[str, float]) -> tuple[float, float, float]:
    return (c["Easting2"] - c["Easting1"], c["Northing2"] - c["Northing1"],
            math.radians(c["Heading2"] - c["Heading1"]))


def _thesis_u_zr(c: dict[str, float], d_tx: float, d_tz: float, d_beta: float,
                 slip: bool = True) -> float:
    """U_zr of the listing (eqs. 6.4-6.5: forward differences, step = the uncertainty)."""
    tx, tz, beta = _nominal(c)
    zr = _thesis_zr(c, tx, tz, beta)[1]
    g_tx = (_thesis_zr(c, tx + d_tx, tz, beta)[1] - zr) / d_tx
    g_tz = (_thesis_zr(c, tx, tz + d_tz, beta)[1] - zr) / d_tz
    g_beta = (_thesis_zr(c, tx, tz, beta + d_beta)[1] - zr) / (d_tx if slip else d_beta)
    return math.sqrt((g_tx * d_tx) ** 2 + (g_tz * d_tz) ** 2 + (g_beta * d_beta) ** 2)


def test_listing_reproduces_the_thesis_numbers(thesis) -> None:
    c = thesis
    assert c["f"] / c["ps"] == pytest.approx(968.0)          # the camera of config/camera.yaml
    zr = _thesis_zr(c, *_nominal(c))[1]
    assert zr == pytest.approx(6.1633, abs=1e-4)             # Calculated_Distance; Table 6.3: 6.1
    # U_zr as listed (GPS step 2 m, compass 1 deg)
    assert _thesis_u_zr(c, c["delta_tx"], c["delta_tz"], c["delta_beta"]) == \
        pytest.approx(10.050, abs=1e-3)
    # Table 6.3 (GPS 0.5 m, compass 0.25 deg): 2.51 for the 6.4 m target
    assert _thesis_u_zr(c, 0.5, 0.5, math.radians(0.25)) == pytest.approx(2.51, abs=0.005)
    # Table 6.4 (doubled: 1 m, 0.5 deg): 5.025
    assert _thesis_u_zr(c, 1.0, 1.0, math.radians(0.5)) == pytest.approx(5.025, abs=5e-4)


def test_the_slip_suppresses_the_heading_term(thesis) -> None:
    c = thesis
    tx, tz, beta = _nominal(c)
    zr = _thesis_zr(c, tx, tz, beta)[1]
    d_beta = c["delta_beta"]
    change = _thesis_zr(c, tx, tz, beta + d_beta)[1] - zr
    slip_term = change / c["delta_tx"] * d_beta
    true_term = change / d_beta * d_beta
    assert slip_term / true_term == pytest.approx(d_beta / c["delta_tx"])   # 0.0087
    assert abs(true_term) > 0.5 and abs(slip_term) < 0.005
    fixed = _thesis_u_zr(c, c["delta_tx"], c["delta_tz"], d_beta, slip=False)
    assert fixed > _thesis_u_zr(c, c["delta_tx"], c["delta_tz"], d_beta)


def _equivalent_problem(c: dict[str, float], sigma_gps: float, sigma_heading: float) -> dict:
    """DESIGN.md's world with camera 2 where the thesis's equations put it:
    C_2 = C_1 + R_2 [tx, 0, tz] (R_2 camera 2 -> world at Heading2). Noise: GPS on view 2
    only (the thesis perturbs tx, tz: view 2's position relative to view 1, isotropic in
    the ground plane), compass on view 1 only (perturbing beta with T fixed in camera 2's
    frame is turning camera 1), no pixel noise (not modelled in the thesis)."""
    tx, tz, _ = _nominal(c)
    h1, h2 = c["Heading1"], c["Heading2"]
    c2 = rotation_world_camera(h2) @ np.array([tx, 0.0, tz])
    cam = {"fx": c["f"] / c["ps"], "fy": c["f"] / c["ps"], "cx": c["rx"] / 2,
           "cy": c["ry"] / 2, "width": int(c["rx"]), "height": int(c["ry"])}
    return {
        "camera": cam, "mount": {"up_m": 1.5}, "heading_reference": "grid",
        "sigma": {"position_m": 0.0, "heading_deg": 0.0, "pixel": 0.0},
        "views": [
            {"easting": c["Easting1"], "northing": c["Northing1"], "heading_deg": h1,
             "pixel": [c["px1"], c["py1"]], "sigma": {"heading_deg": sigma_heading}},
            {"easting": c["Easting1"] + float(c2[0]), "northing": c["Northing1"] + float(c2[1]),
             "heading_deg": h2, "pixel": [c["px2"], c["py2"]],
             "sigma": {"position_m": sigma_gps}},
        ],
        "uncertainty": {"method": "linear"},
    }


def test_relative_pose_algebra_is_the_theses(thesis) -> None:
    """With T in the right frame, DESIGN.md's X2 = R X1 + T is the listing's system
    (T_design = -T_thesis): the same depths to machine precision."""
    c = thesis
    tx, tz, beta = _nominal(c)
    m1, m2 = _normalised(c)
    r = np.array([[math.cos(beta), 0, -math.sin(beta)], [0, 1, 0],
                  [math.sin(beta), 0, math.cos(beta)]])
    np.testing.assert_allclose(rotation_world_camera(c["Heading2"]).T
                               @ rotation_world_camera(c["Heading1"]), r, atol=1e-12)
    zl, zr = two_view_depths(m1, m2, r, -np.array([tx, 0.0, tz]))
    assert (zl, zr) == pytest.approx(_thesis_zr(c, tx, tz, beta), rel=1e-12)


def test_avloc_gives_the_theses_range_and_a_correct_sigma(thesis) -> None:
    c = thesis
    tx, tz, beta = _nominal(c)
    _, m2 = _normalised(c)
    zr = _thesis_zr(c, tx, tz, beta)[1]
    result = locate_data(_equivalent_problem(c, 0.5, 0.25))
    # Range from camera 2. The thesis's A\B puts the target on ray 2 at its closest
    # approach to ray 1 (range zr |m2|); avloc minimises the reprojection error over both
    # views, and the two recorded rays miss each other by ~0.2 m vertically (py1 = 356 vs
    # py2 = 374.5 at ~6 m), so the two estimates differ by ~2 %.
    assert result.ranges_m[1] == pytest.approx(zr * np.linalg.norm(m2), rel=0.03)
    # The first-order sigma of the thesis's own F(tx, tz, beta), slip fixed (central
    # differences, steps scaled to each input), GPS 0.5 m and compass 0.25 deg.
    def f(rows):
        return np.array([[_thesis_zr(c, *row)[1]] for row in rows])

    lin = unc.linear_covariance(f, [tx, tz, beta], [0.5, 0.5, math.radians(0.25)])
    sigma_zr = math.sqrt(lin.covariance[0, 0])
    assert sigma_zr == pytest.approx(2.52, abs=0.01)
    assert result.range_sigma_m[1] == pytest.approx(sigma_zr * np.linalg.norm(m2), rel=0.03)
    # This geometry is far from linear (0.5 m of GPS noise on a 1.3 m baseline); `auto`
    # says so and falls back to Monte Carlo.
    auto = locate_data({**_equivalent_problem(c, 0.5, 0.25), "uncertainty": {}})
    assert auto.covariance_method == "monte_carlo"


def test_thesis_data_in_design_frames_is_degenerate(thesis) -> None:
    """The recorded easting/northing/headings/pixels read with DESIGN.md's frames: the
    rays diverge, and avloc says so (exit 3) rather than inventing a range."""
    c = thesis
    problem = {
        "camera": {"fx": 968.0, "fy": 968.0, "cx": 320.0, "cy": 240.0, "width": 640,
                   "height": 480},
        "mount": {"up_m": 1.5}, "heading_reference": "grid",
        "views": [{"easting": c["Easting1"], "northing": c["Northing1"],
                   "heading_deg": c["Heading1"], "pixel": [c["px1"], c["py1"]]},
                  {"easting": c["Easting2"], "northing": c["Northing2"],
                   "heading_deg": c["Heading2"], "pixel": [c["px2"], c["py2"]]}],
    }
    with pytest.raises(DegenerateGeometryError, match="behind"):
        locate_data(problem)
