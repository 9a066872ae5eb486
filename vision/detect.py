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

import dataclasses

import numpy as np
from numpy.typing import NDArray

from vision.detect_candidates import cross_candidates
from vision.detect_hough import detect_hough
from vision.detect_pattern import detect_pattern, verify_at
from vision.detect_track import TrackedDetection, anchor, track_cheap
from vision.detect_types import (
    DETECTORS,
    DetectConfig,
    Detection,
    DetectionResult,
    HoughConfig,
    PatternConfig,
)
from vision.target import TargetSpec

__all__ = ["DETECTORS", "DetectConfig", "Detection", "DetectionResult", "HoughConfig",
           "PatternConfig", "as_gray", "detect", "track", "warm_up"]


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
    """The detection moved by (dx, dy) px (from a crop's to the full image's pixels)."""
    d = np.array([dx, dy])
    b = det.bbox
    return dataclasses.replace(det, center_px=det.center_px + d,
                               bbox=(b[0] + dx, b[1] + dy, b[2] + dx, b[3] + dy),
                               ellipse_center_px=det.ellipse_center_px + d)


def detect(image: NDArray, detector: str = "pattern", config: DetectConfig | None = None,
           target: TargetSpec | None = None,
           roi: tuple[float, float, float, float] | None = None,
           expected_diameter_px: float | None = None) -> DetectionResult:
    """Find the target in `image`.

    `roi` = (x_min, y_min, x_max, y_max) pixels restricts the search (faster) and
    `expected_diameter_px` (from a predicted range, eq. 5.2) narrows the accepted sizes.
    Coordinates in the result are always those of the full image.
    """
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


TRACK_WINDOW_DIAMETERS = 1.5  # the window search's half-width, in predicted diameters
TRACK_WINDOW_PAD_PX = 16.0    # ... plus this (the prediction's own error)


def track(image: NDArray, previous: Detection | None = None,
          config: DetectConfig | None = None, target: TargetSpec | None = None, *,
          center_px: NDArray | None = None, diameter_px: float | None = None
          ) -> DetectionResult:
    """The pattern detector's tracking mode: look for the target where it was (`previous`)
    or is predicted to be (`center_px`, `diameter_px`, e.g. from the robot's pose),
    cheapest first: (0) when `previous` is a tracked detection (this function's answer
    for the last frame), the cheap check at the prediction (vision.detect_track: the line
    fit, the rim on rays, the size against the last full verification's, ~10x cheaper);
    (1) verify it at that place and size (not a small disc: its window search is
    cheaper); (2) search a window of TRACK_WINDOW_DIAMETERS diameters +
    TRACK_WINDOW_PAD_PX about it for that size; (3) search the whole image.
    `DetectionResult.search` says which answered. Its detection is a TrackedDetection
    (a Detection with what the next frame's cheap check needs). With no prediction it is
    `detect`."""
    config = config or DetectConfig()
    target = target or TargetSpec()
    gray = as_gray(image)
    if previous is not None:
        center = np.asarray(previous.center_px, dtype=float) if center_px is None \
            else np.asarray(center_px, dtype=float)
        axes, angle = previous.axes_px, previous.angle_deg
        if diameter_px is not None:
            k = diameter_px / previous.diameter_px
            axes = (axes[0] * k, axes[1] * k)
    elif center_px is not None and diameter_px is not None:
        center = np.asarray(center_px, dtype=float)
        axes, angle = (float(diameter_px), float(diameter_px)), 0.0
    else:
        return _anchored(gray, detect(gray, "pattern", config, target), config, target)
    if isinstance(previous, TrackedDetection):
        scale = 1.0 if diameter_px is None else diameter_px / previous.diameter_px
        det = track_cheap(gray, previous, center, scale, config.pattern, target)
        if det is not None:
            return DetectionResult("pattern", (det,), search="cheap")
    return _anchored(gray, _track_search(gray, center, axes, angle, config, target),
                     config, target)


def _anchored(gray: NDArray[np.uint8], found: DetectionResult, config: DetectConfig,
              target: TargetSpec) -> DetectionResult:
    """`found` with its best detection as the anchor of the next frame's cheap check."""
    if not found.found:
        return found
    best = anchor(gray, found.candidates[0], target, config.pattern)
    return dataclasses.replace(found, candidates=(best, *found.candidates[1:]))


def _track_search(gray: NDArray[np.uint8], center: NDArray, axes: tuple[float, float],
                  angle: float, config: DetectConfig, target: TargetSpec) -> DetectionResult:
    """Tracking's searches, cheapest first: verified at the prediction (not a small
    disc), in a window about it, in the whole image."""
    h, w = gray.shape
    if np.all(np.isfinite(center)) and -0.5 <= center[0] <= w - 0.5 \
            and -0.5 <= center[1] <= h - 0.5:
        # a small disc (the small-disc path's sizes) goes to the window search: its
        # verification at the prediction (the small model's size and shape search, then
        # the diameter fit) took 20 ms where the window search took 8 ms on the same 80 m
        # frames of bench vision's sequences (dev seed 11, one process), and its first
        # look fails a prediction 2-3 px off, as theirs often are
        if axes[0] > config.pattern.small_max_diameter_px:
            det = verify_at(gray, center, axes, angle, config.pattern, target)
            if det is not None:
                return DetectionResult("pattern", (det,), search="verify")
        reach = TRACK_WINDOW_DIAMETERS * axes[0] + TRACK_WINDOW_PAD_PX
        roi = (center[0] - reach, center[1] - reach, center[0] + reach, center[1] + reach)
        found = detect(gray, "pattern", config, target, roi=roi, expected_diameter_px=axes[0])
        if found.found:
            return dataclasses.replace(found, search="window")
    return dataclasses.replace(detect(gray, "pattern", config, target), search="full")


WARM_UP_DISTANCES_PER_DIAMETER = (30.0, 70.0)  # the warm-up's targets' distances over the
# disc's diameter: a 32 px disc (the main path, its rim and diameter fits) and a 14 px one
# (the small-disc path) in a 160 x 120 frame


def warm_up(config: DetectConfig | None = None, target: TargetSpec | None = None) -> None:
    """Compile every kernel of vision.detect_kernels (numba) before a caller needs them, by
    running the detector (`config`, `target`: the caller's, so its paths are the ones
    compiled) and the tracker once on tiny rendered frames with a target: the
    main path, the small-disc path, the cheap check, its pre-centring and the window
    search, so each kernel is compiled for the argument types the real calls pass. It takes
    30-60 s in a fresh checkout (compiling), ~1-2 s once numba's on-disk cache holds them
    (loading), ~0 when this process has them already; the caller times it (vision/ reads
    no clock). A mission calls it before its first motor command, bench vision before its
    timing loops, so the compile lands in neither a moving mission nor a timed frame."""
    from vision import detect_kernels
    from vision.camera import CameraModel
    from vision.render import SceneOptions, facing_target, render_scene

    if all(getattr(detect_kernels, name).signatures for name in detect_kernels.__all__):
        return  # (compiled already in this process)
    config = config or DetectConfig()
    target = target or TargetSpec()
    camera = CameraModel.from_focal_mm(5.4, 5.6, 160, 120)
    options = SceneOptions(noise_sigma_dn=2.0, blur_sigma_px=0.5)
    rng = np.random.default_rng(0)
    for distance_per_diameter in WARM_UP_DISTANCES_PER_DIAMETER:
        distance_m = distance_per_diameter * target.diameter_m
        frames = []
        for k in range(3):  # (a target that moves a few px a frame, as tracked ones do)
            pose, placement = facing_target(distance_m, 0.0, center_up_m=1.5,
                                            lateral_m=0.02 * k * distance_m / 30.0,
                                            roll_deg=20.0 + k, spec=target)
            frames.append(render_scene(camera, pose, placement, options, rng).image)
        # the crossing-led candidates' kernel (their search runs only on a frame where
        # nothing else is found, which these are not)
        cross_candidates(frames[0], config.pattern.min_diameter_px,
                         config.pattern.cross_max_diameter_px, target.line_count, 1)
        found = track(frames[0], config=config, target=target)  # the full search, anchored
        if not found.found:
            continue
        best = found.best
        again = track(frames[1], best, config, target)  # the cheap check at the last place
        if again.found:
            best = again.best
        # a prediction off by half a radius (the pre-centring), then one with no previous
        # detection (verified at the prediction, then the window search)
        off = np.asarray(best.center_px, dtype=float) + 0.25 * best.diameter_px
        track(frames[2], best, config, target, center_px=off)
        track(frames[2], None, config, target, center_px=off, diameter_px=best.diameter_px)
    # two kernels these frames do not reach from Python, compiled by one call with the real
    # calls' argument types: the disc's contrast off its lines (only where a core's
    # contrast fails, which a target's here never does) and the sector medians (the
    # region verification calls them inside vision.detect_kernels.rim_ncc, whose cached
    # code does not compile them)
    detect_kernels.off_lines_contrast(np.zeros((4, 2)), np.zeros(4), np.ones(4), 0.0, 0.0,
                                      1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.85, 0.2, 0.85,
                                      target.line_count, 0.1, 1.0, 1.0, 0.05, 8, 0.5)
    detect_kernels.sector_medians(np.zeros(0), np.zeros(0, np.int64), 0.0, 3, 8)
    # and the small path's fine windows (only where its coarse pass keeps a place)
    tile = detect_kernels.window_mosaic(np.zeros((4, 4), np.uint8), np.ones(1, np.int64),
                                        np.ones(1, np.int64), 1, 3, 1)
    detect_kernels.mosaic_peaks(tile, tile, np.ones(1, np.int64), np.ones(1, np.int64), 1, 3,
                                1, 1, 4, 4, 10.0, 1)
    # the rim fit's numpy form's steps (only where kn.rim_fit leaves a near-singular fit to
    # cv2.fitEllipse)
    detect_kernels.rim_inliers(np.zeros((8, 2)), 0.0, 0.0, 1.0, 1.0, 0.0, np.ones(8, bool))
    detect_kernels.rim_squareness(np.zeros((8, 2)), np.zeros(8), 0.35, 8)
    # the line fit (the small path's and the lines-end look's crossing: these frames'
    # targets, on textured ground, may all be found by the region path first)
    detect_kernels.lines_fit_lm(np.column_stack((np.arange(8.0), np.arange(8.0) % 3)),
                                np.arange(8.0) - 3.5, np.array([3.0, 1.0, 0.3, 1.9]),
                                np.ones(2), 1.0, 2, 1e-6, 1e-3, 1e-3)
    # the background's reduced image (these frames are too small to be reduced: ~160 px)
    detect_kernels.area_mean(np.zeros((4, 4), np.uint8), 4)
    # the flood form of a region's filled moments (mask_regions computes them from the
    # region's runs; the flood is the numpy form's, vision.detect_regions._components)
    detect_kernels.filled_region_moments(np.ones((3, 3), np.uint8), 0, 0, 3, 3, 0, 0)
    # the crossing-led search's levels pre-test (only where nothing else is found), on a
    # whole frame and on a tracking window's crop (not contiguous)
    for img in (np.zeros((8, 8), np.uint8), np.zeros((8, 9), np.uint8)[:, :8]):
        detect_kernels.levels_verdicts(img, np.ones(1), np.ones(1), np.eye(2)[None],
                                       np.ones(1), 3, 1.25, 1.6, 0.85, np.zeros(2),
                                       np.zeros(3), 8, 12.0, True, 0.3, 0.2, 0.85,
                                       target.line_count, 0.1, 1.0, 1.0, 0.05, 0.5)
    # the crossing candidates' sub-pixel refinement (only where a crossing passes) and the
    # first look's maps (on every region; compiled here too, whatever these frames find)
    detect_kernels.refined_points(np.zeros((1, 2)), np.zeros(9, np.float32),
                                  np.zeros(9, np.float32))
    detect_kernels.first_look_maps(np.zeros((1, 2)), np.eye(2)[None], np.zeros((4, 2)))
    # and the narrow crossings' halved rows (only where nothing else is found), on a whole
    # frame and on a tracking window's crop (not contiguous)
    for img in (np.zeros((4, 4), np.uint8), np.zeros((4, 5), np.uint8)[:, :4]):
        detect_kernels.halved_rows(img)
    # the small model's pixels (the small path's and the lines-end look's: only where the
    # particle analysis finds nothing, which these frames' targets do not leave)
    lin_of_dn = np.zeros(256)
    lin_of_dn.setflags(write=False)  # (as the real calls' table: read-only, its own type)
    detect_kernels.small_model_pixels(np.zeros((4, 2)), np.zeros(4), lin_of_dn, 0.0, 0.0,
                                      1.0, 0.5, 0.6, 0.7, 0.8, 0.9, 1)
    # and the diameter fit's kernels that the compiled rounds (detect_kernels.
    # disc_fit_round) reach only inside their own code: the small disc's rough size scan
    # (disc_problem, disc_model), the numpy form's fall-back fit (disc_model, disc_fit_lm,
    # rim_band), by one fit of each about a disc of the last frame; and the lines' model
    # (lines_brightness, inside detect_kernels.cross_fit on the main path)
    from vision import disc_diameter

    gray = as_gray(frames[0])
    center = np.array([0.5 * gray.shape[1], 0.5 * gray.shape[0]])
    e_mat, lines = np.diag([6.0, 5.0]), [0.3, 0.3 + 0.5 * np.pi]
    half_width = 0.5 * target.line_width_m / target.radius_m
    for fit in (disc_diameter.fit_diameter, disc_diameter._fit_diameter_numpy):
        fit(gray, center, e_mat, center, lines, half_width, config.pattern.camera_gamma,
            0.8, rough=True)
    detect_kernels.lines_brightness(np.zeros((4, 2)), 0.0, 0.0, np.zeros(2), np.ones(2), 1.0)
