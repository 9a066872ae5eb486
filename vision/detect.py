"""Finding the target in a grey-level image: one interface, two detectors.

``detect(image, detector="pattern" | "hough", config, target, roi, expected_diameter_px)``
returns a `DetectionResult`: ``found``, the ranked ``candidates`` and the ``best`` one.
"Not found" is an answer (found=False), not an error.

- "hough" (vision.detect_hough): Canny edges + the circular Hough transform (eqs. 4.1-4.3,
  cv2.HoughCircles), radius bounds from the expected size when known. It finds circles,
  not the target: any round thing counts, as in the thesis.
- "pattern" (vision.detect_pattern): the thesis's pattern matching (ch. 4): threshold
  (4.4), particle analysis (connected regions, area, bounding box, aspect ratio 4.5-4.6),
  filters, the template fitted to each candidate's ellipse (oblique views included) and
  normalised cross-correlation (4.7) above a threshold. Its centre is the crossing of the
  two lines, fitted to sub-pixel accuracy: a line crossing maps exactly under perspective
  while the centre of the rim's ellipse is biased on oblique views.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pydantic
from numpy.typing import NDArray
from pydantic.dataclasses import dataclass as checked_dataclass

from config.errors import STRICT_CONFIG
from vision.target import TargetSpec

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
    min_axis_ratio: float = pydantic.Field(default=0.3, gt=0, le=1,
                                           description="minor/major axis (obliquity limit)")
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
                                               "of the radius, discs of 14 px or more")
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
    small_min_contrast_dn: float = pydantic.Field(default=14.0, ge=0,
                                                  description="small-disc candidates: "
                                                  "darkest parts against the sides")
    small_candidates: int = pydantic.Field(default=6, ge=0,
                                           description="small-disc candidates verified")
    small_min_share: float = pydantic.Field(default=0.25, ge=0, le=1,
                                            description="small-disc candidates: the cross's "
                                            "angular-harmonic share of a ring's variance")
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

    def to_dict(self) -> dict:
        return {"center_px": [float(self.center_px[0]), float(self.center_px[1])],
                "diameter_px": float(self.diameter_px),
                "axes_px": [float(self.axes_px[0]), float(self.axes_px[1])],
                "angle_deg": float(self.angle_deg), "score": float(self.score),
                "bbox": [float(b) for b in self.bbox],
                "ellipse_center_px": [float(self.ellipse_center_px[0]),
                                      float(self.ellipse_center_px[1])],
                "center_method": self.center_method}


@dataclass(frozen=True)
class DetectionResult:
    detector: str
    candidates: tuple[Detection, ...]  # ranked, best first

    @property
    def found(self) -> bool:
        return len(self.candidates) > 0

    @property
    def best(self) -> Detection | None:
        return self.candidates[0] if self.candidates else None


def as_gray(image: NDArray) -> NDArray[np.uint8]:
    """A uint8 grey-level view of an image (H, W), (H, W, 3) BGR or (H, W, 4) BGRA."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim != 2:
        raise ValueError(f"expected a grey or colour image, got shape {img.shape}")
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and float(np.nanmax(img, initial=0)) <= 1.0:
            img = img * 255.0
        img = np.clip(np.nan_to_num(img), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def _clip_roi(roi: tuple[float, float, float, float] | None, shape: tuple[int, int]
              ) -> tuple[int, int, int, int]:
    h, w = shape
    if roi is None:
        return 0, 0, w, h
    x0, y0, x1, y1 = (int(round(v)) for v in roi)
    x0, y0 = max(0, min(x0, w)), max(0, min(y0, h))
    x1, y1 = max(x0, min(x1, w)), max(y0, min(y1, h))
    return x0, y0, x1, y1


def _offset(det: Detection, dx: float, dy: float) -> Detection:
    d = np.array([dx, dy])
    b = det.bbox
    return Detection(center_px=det.center_px + d, diameter_px=det.diameter_px,
                     axes_px=det.axes_px, angle_deg=det.angle_deg, score=det.score,
                     bbox=(b[0] + dx, b[1] + dy, b[2] + dx, b[3] + dy),
                     ellipse_center_px=det.ellipse_center_px + d,
                     center_method=det.center_method)


def detect(image: NDArray, detector: str = "pattern", config: DetectConfig | None = None,
           target: TargetSpec | None = None,
           roi: tuple[float, float, float, float] | None = None,
           expected_diameter_px: float | None = None) -> DetectionResult:
    """Find the target in `image`.

    `roi` = (x_min, y_min, x_max, y_max) pixels restricts the search (faster) and
    `expected_diameter_px` (from a predicted range, eq. 5.2) narrows the accepted sizes.
    Coordinates in the result are always those of the full image.
    """
    from vision.detect_hough import detect_hough
    from vision.detect_pattern import detect_pattern

    if detector not in DETECTORS:
        raise ValueError(f"detector must be one of {DETECTORS} (got {detector!r})")
    config = config or DetectConfig()
    target = target or TargetSpec()
    gray = as_gray(image)
    x0, y0, x1, y1 = _clip_roi(roi, gray.shape)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return DetectionResult(detector=detector, candidates=())
    crop = gray[y0:y1, x0:x1]
    if detector == "hough":
        found = detect_hough(crop, config.hough, expected_diameter_px)
    else:
        found = detect_pattern(crop, config.pattern, target, expected_diameter_px,
                               full_width_px=gray.shape[1])
    if x0 or y0:
        found = [_offset(d, x0, y0) for d in found]
    return DetectionResult(detector=detector, candidates=tuple(found))
