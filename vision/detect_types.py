"""The detectors' shared types: their settings and their results (a leaf of vision/).

`vision.detect` (the one entry point), `vision.detect_pattern` and `vision.detect_hough`
import these; nothing here imports a detector, so there is no import cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pydantic
from numpy.typing import NDArray
from pydantic.dataclasses import dataclass as checked_dataclass

from config.errors import STRICT_CONFIG

DETECTORS = ("pattern", "hough")


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class PatternConfig:
    """Settings of the pattern-matching detector (config/detect.yaml, `pattern:`)."""

    threshold: Literal["local", "otsu", "fixed"] = "local"
    fixed_threshold_dn: int = pydantic.Field(default=90, ge=1, le=254,
                                             description="eq. 4.4 T for threshold=fixed")
    local_window_frac: float = pydantic.Field(default=0.25, gt=0, le=1,
                                              description="background window, fraction of width")
    local_ratio: float = pydantic.Field(default=0.65, gt=0, lt=1,
                                        description="dark if below this ratio of the background")
    presmooth_px: float = pydantic.Field(default=0.0, ge=0, le=5,
                                         description="Gaussian sigma before thresholding")
    small_closing_px: int = pydantic.Field(default=3, ge=1, le=9,
                                           description="closing of small discs' masks")
    min_diameter_px: float = pydantic.Field(default=7.0, ge=3)
    max_diameter_px: float = pydantic.Field(default=600.0, gt=0)
    expected_tolerance: float = pydantic.Field(default=0.6, gt=0, le=4,
                                               description="accepted +-fraction about an "
                                               "expected diameter")
    aspect_ratio_min: float = pydantic.Field(default=0.2, gt=0, description="eq. 4.6 w/h")
    aspect_ratio_max: float = pydantic.Field(default=5.0, gt=0)
    bbox_fill_min: float = pydantic.Field(default=0.4, gt=0, le=1,
                                          description="region area / bounding box area")
    bbox_fill_max: float = pydantic.Field(default=1.0, gt=0, le=1)
    min_axis_ratio: float = pydantic.Field(default=0.25, gt=0, le=1,
                                           description="minor/major axis (obliquity limit: "
                                           "0.25 is ~75 degrees; a target turned 60 "
                                           "degrees and seen 13 degrees off the camera's "
                                           "axis reads 0.30)")
    min_contrast_dn: float = pydantic.Field(default=12.0, ge=0,
                                            description="background minus disc level")
    ncc_cross_min: float = pydantic.Field(default=0.7, ge=-1, le=1,
                                          description="eq. 4.7 over the disc (the lines)")
    min_rim_inliers: float = pydantic.Field(default=0.75, ge=0, le=1,
                                            description="rim points within ~1 px of the "
                                            "fitted ellipse, fraction")
    max_rim_squareness: float = pydantic.Field(default=0.055, gt=0,
                                               description="4th angular harmonic of the "
                                               "rim's radius (a square's corners), fraction "
                                               "of the radius, discs of 14 px or more; a "
                                               "rim's least-squares harmonic over it by 3 "
                                               "of its standard errors is a square that no "
                                               "path takes")
    ncc_rim_min: float = pydantic.Field(default=0.6, ge=-1, le=1,
                                        description="eq. 4.7 over the rim (the disc's shape)")
    max_line_angle_error_deg: float = pydantic.Field(default=15.0, gt=0, le=90,
                                                     description="lines' spacing, through "
                                                     "the ellipse")
    max_line_extension: float = pydantic.Field(default=0.25, gt=0,
                                               description="brightness past the lines' ends "
                                               "less beside them, fraction of the line "
                                               "contrast (darker: twice this of the "
                                               "disc's)")
    max_wide_lines_gain: float = pydantic.Field(
        default=0.08, gt=0, le=2,
        description="eq. 4.7 over the disc of a model with lines twice the target's width "
        "(0.1 of the diameter) may beat the target's own model by at most this (a bright "
        "cross of wider lines on a dark square; 0-0.02 on targets)")
    min_line_width_px: float = pydantic.Field(
        default=0.4, ge=0,
        description="the narrower line's width in the image (the target's 0.1 of the disc "
        "seen through the ellipse), px: a line narrower keeps under ~20 % of its contrast "
        "after a 0.5-0.8 px blur, the cross test has nothing to test (0 = off)")
    ncc_rim_min_large: float = pydantic.Field(default=0.5, ge=-1, le=1,
                                              description="the same for discs over 24 px")
    camera_gamma: float = pydantic.Field(default=2.2, ge=1, le=3,
                                         description="grey = light ** (1/gamma); 1 = linear")
    template_blur_px: float = pydantic.Field(default=0.7, ge=0)
    max_candidates: int = pydantic.Field(default=40, ge=1,
                                         description="regions verified per image, by shape")
    refine_iterations: int = pydantic.Field(default=5, ge=0)
    split_px: int = pydantic.Field(default=2, ge=0, le=5,
                                   description="binary erosion that parts a disc from "
                                   "dark things touching it (0 = off)")
    small_max_diameter_px: float = pydantic.Field(default=16.0, ge=0,
                                                  description="discs up to this size also "
                                                  "get the small-disc path (0 = off)")
    small_min_contrast_dn: float = pydantic.Field(default=5.0, ge=0,
                                                  description="small-disc candidates: the "
                                                  "disc, its lines eroded away, darker than "
                                                  "each of its four sides by more, DN")
    small_undark_min_ncc_support: float = pydantic.Field(
        default=0.91, ge=-1, le=2,
        description="the first small-disc crossing, when its disc fails "
        "small_min_contrast_dn, is taken only if the small fit's eq. 4.7 over the model's "
        "support reaches this (unitless; over 1 = never)")
    small_undark_min_lines_end_gain: float = pydantic.Field(
        default=1.4, ge=0,
        description="... and the model with its lines running on past the rim leaves this "
        "many times its residual sum of squares (the lines end at the rim; unitless)")
    small_candidates: int = pydantic.Field(default=6, ge=0,
                                           description="small-disc candidates verified")
    small_min_share: float = pydantic.Field(default=0.2, ge=0, le=1,
                                            description="small-disc candidates: the cross's "
                                            "angular-harmonic share of the rings' variance")
    small_ncc_min: float = pydantic.Field(default=0.8, ge=-1, le=1,
                                          description="eq. 4.7, whole target model in "
                                          "linear light")
    small_max_disc_ratio: float = pydantic.Field(default=0.6, gt=0, le=1,
                                                 description="disc / background light")
    small_min_line_ratio: float = pydantic.Field(default=1.1, ge=0,
                                                 description="a small disc's lines / "
                                                 "background light (white lines)")
    small_max_corner: float = pydantic.Field(default=0.12, gt=0,
                                             description="darkness just outside a small "
                                             "disc's rim, fraction of its contrast")
    cross_max_diameter_px: float = pydantic.Field(
        default=64.0, ge=0,
        description="when nothing else is found, candidates from the lines' crossing for "
        "discs over small_max_diameter_px up to this size at 640 px of the image's full "
        "width, in proportion at other widths (128 px at 1280: a fixed 64 px never reached "
        "20 m's 96 px disc there; 0 = off)")

    @pydantic.model_validator(mode="after")
    def _ordered(self) -> PatternConfig:
        if self.max_diameter_px <= self.min_diameter_px:
            raise ValueError("max_diameter_px must exceed min_diameter_px")
        if self.aspect_ratio_max <= self.aspect_ratio_min:
            raise ValueError("aspect_ratio_max must exceed aspect_ratio_min")
        if self.bbox_fill_max <= self.bbox_fill_min:
            raise ValueError("bbox_fill_max must exceed bbox_fill_min")
        return self


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class HoughConfig:
    """Settings of the Canny + circular Hough detector (config/detect.yaml, `hough:`)."""

    method: Literal["gradient", "gradient_alt"] = "gradient"
    median_blur_px: int = pydantic.Field(default=5, ge=0, le=31,
                                         description="median filter before Canny (odd, 0=off)")
    dp: float = pydantic.Field(default=1.0, ge=1, description="accumulator resolution ratio")
    canny_high: float = pydantic.Field(default=100.0, gt=0, description="Canny upper threshold")
    accumulator_threshold: float = pydantic.Field(default=18.0, gt=0,
                                                  description="votes for a circle (param2)")
    min_radius_px: int = pydantic.Field(default=4, ge=1)
    max_radius_px: int = pydantic.Field(default=0, ge=0, description="0 = half the image")
    radius_tolerance: float = pydantic.Field(default=0.35, gt=0, lt=1,
                                             description="+-fraction about an expected radius")
    min_dist_px: float = pydantic.Field(default=0.0, ge=0, description="0 = min radius")
    min_edge_support: float = pydantic.Field(default=0.0, ge=0, le=1,
                                             description="fraction of the rim on edges")
    max_candidates: int = pydantic.Field(default=10, ge=1)

    @pydantic.field_validator("median_blur_px")
    @classmethod
    def _odd(cls, v: int) -> int:
        if v and v % 2 == 0:
            raise ValueError("median_blur_px must be odd or 0")
        return v


@checked_dataclass(config=STRICT_CONFIG, frozen=True)
class DetectConfig:
    """config/detect.yaml, `detect:`: the default detector and each one's settings."""

    detector: Literal["pattern", "hough"] = "pattern"
    pattern: PatternConfig = pydantic.Field(default_factory=PatternConfig)
    hough: HoughConfig = pydantic.Field(default_factory=HoughConfig)


@dataclass(frozen=True)
class Detection:
    """One candidate target in an image (pixels, OpenCV convention)."""

    center_px: NDArray[np.float64]          # best centre: the line crossing when fitted
    diameter_px: float                      # apparent size: the ellipse's major axis
    axes_px: tuple[float, float]            # (major, minor) full axes
    angle_deg: float                        # major axis angle from the image x axis
    score: float                            # correlation (pattern) or edge support (hough)
    bbox: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
    ellipse_center_px: NDArray[np.float64]  # centre of the rim ellipse
    center_method: str                      # "lines", "ellipse" or "circle"
    # 1-sigma uncertainty of diameter_px, px: the detector's own error model (measured on
    # rendered scenes, `avloc bench vision`), for known-size ranging (eq. 5.2)
    diameter_sigma_px: float = math.nan

    def to_dict(self) -> dict:
        return {"center_px": [float(self.center_px[0]), float(self.center_px[1])],
                "diameter_px": float(self.diameter_px),
                "axes_px": [float(self.axes_px[0]), float(self.axes_px[1])],
                "angle_deg": float(self.angle_deg), "score": float(self.score),
                "bbox": [float(b) for b in self.bbox],
                "ellipse_center_px": [float(self.ellipse_center_px[0]),
                                      float(self.ellipse_center_px[1])],
                "center_method": self.center_method,
                "diameter_sigma_px": float(self.diameter_sigma_px)}


@dataclass(frozen=True)
class DetectionResult:
    detector: str
    candidates: tuple[Detection, ...]  # ranked, best first
    search: str = "full"  # "full" (the image or ROI), or the tracking mode's "cheap",
    # "verify" or "window" (vision.detect.track)

    @property
    def found(self) -> bool:
        return len(self.candidates) > 0

    @property
    def best(self) -> Detection | None:
        return self.candidates[0] if self.candidates else None
