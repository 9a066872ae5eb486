"""The outline's disc-or-square verdict (vision.detect_square, detect_pattern._square_outline)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.vision.test_detect_pattern import CAM, HIGH_NOISE, LOW_NOISE, _cross_on_square
from vision import detect_pattern as dp
from vision.detect import PatternConfig
from vision.detect_square import square_log_ratio
from vision.render import SceneOptions, facing_target, render_scene
from vision.target import TargetSpec

# crosses along the sides of dark squares (render's clutter, low noise) that every other
# test of the main path takes: (disc of equal area, px; seed)
_PASSING_SQUARES = ((17.0, 0), (17.0, 4), (17.0, 10), (18.0, 0), (19.0, 0), (20.0, 10))


def test_crosses_on_dark_squares_that_pass_every_other_test_read_square(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Squares of 15-18 px with a cross along their sides, corners off the lines: found with
    the outline's verdict off (every other test passes them), none with it on; their
    outlines read square well over the bound."""
    spec, cfg = TargetSpec(), PatternConfig()
    frames = [_cross_on_square(s, disc, 1.0, 45.0, noise=LOW_NOISE)
              for disc, s in _PASSING_SQUARES]
    assert not any(dp.detect_pattern(f, cfg, spec) for f in frames)
    monkeypatch.setattr(dp, "_square_outline", lambda *a: None)
    found = [dp.detect_pattern(f, cfg, spec) for f in frames]
    assert all(found)
    for f, dets in zip(frames, found, strict=True):
        fit = square_log_ratio(f, dets[0], spec, cfg)
        assert fit is not None
        assert fit.log_ratio > dp._OUTLINE_MAX_LOG_RATIO
        assert fit.sides_seen >= dp._OUTLINE_MIN_SIDES


@pytest.mark.parametrize("noise", [LOW_NOISE, HIGH_NOISE], ids=["low", "high"])
def test_targets_of_14_to_28_px_read_disc(noise: dict) -> None:
    """The target at 35-65 m (28-15 px at 640 x 480; 14 px at 65 m and 30 degrees),
    straight on and at 30 degrees, turned about its normal, is found (the verdict on) and
    its outline reads a disc, under the bound by a margin."""
    spec, cfg = TargetSpec(), PatternConfig()
    ratios = []
    for i, (dist, obl) in enumerate((d, o) for d in (35.0, 45.0, 55.0, 65.0)
                                    for o in (0.0, 30.0, -30.0)):
        rng = np.random.default_rng(100 + i)
        pose, placement = facing_target(dist, obl, camera_height_m=1.5,
                                        center_up_m=float(rng.uniform(0.5, 1.0)),
                                        roll_deg=float(rng.uniform(0.0, 90.0)), spec=spec)
        frame = render_scene(CAM, pose, placement, SceneOptions(background="outdoor", **noise),
                             rng)
        dets = dp.detect_pattern(frame.image, cfg, spec)
        assert dets, (dist, obl)
        assert np.hypot(*(dets[0].center_px - frame.truth.center_px)) < 2.0
        fit = square_log_ratio(frame.image, dets[0], spec, cfg)
        if fit is not None:
            ratios.append(fit.log_ratio)
    assert len(ratios) >= 10
    assert max(ratios) < dp._OUTLINE_MAX_LOG_RATIO - 0.05
