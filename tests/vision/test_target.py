"""vision/target: the target's geometry, membership and template."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from config.compose import load_target
from config.errors import InputError, validate
from vision.target import TargetSpec, membership, reflectance, template


def test_defaults_are_the_thesis_target() -> None:
    spec = TargetSpec()
    assert spec.diameter_m == 1.0 and spec.line_count == 2 and spec.has_lines
    assert spec.disc_reflectance < spec.line_reflectance
    np.testing.assert_allclose(np.degrees(spec.line_angles_rad()), [0.0, 90.0])
    assert load_target() == spec  # the shipped config/target.yaml


def test_membership_of_known_points() -> None:
    spec = TargetSpec()
    pts = np.array([[0.0, 0.0], [0.4, 0.0], [0.0, -0.45], [0.3, 0.3], [0.6, 0.0], [0.36, 0.36],
                    [0.0, 0.049], [0.2, 0.051]])
    inside, line = membership(spec, pts)
    np.testing.assert_array_equal(inside, [1, 1, 1, 1, 0, 0, 1, 1])
    np.testing.assert_array_equal(line, [1, 1, 1, 0, 0, 0, 1, 0])


def test_lines_reach_and_count() -> None:
    half = TargetSpec(line_reach=0.5)
    inside, line = membership(half, np.array([[0.2, 0.0], [0.3, 0.0]]))
    assert line.tolist() == [True, False] and inside.all()
    star = TargetSpec(line_count=3, first_line_deg=90.0)
    np.testing.assert_allclose(np.degrees(star.line_angles_rad()), [90.0, 150.0, 210.0])
    plain = TargetSpec(line_count=0)
    value, inside = reflectance(plain, np.array([[0.0, 0.0], [0.2, 0.1]]))
    assert not plain.has_lines and inside.all()
    np.testing.assert_allclose(value, plain.disc_reflectance)


def test_bad_specs_are_rejected_with_the_field_named() -> None:
    with pytest.raises(InputError, match="line_width_m"):
        validate(TargetSpec, {"line_width_m": 0.6}, "target.yaml")
    with pytest.raises(InputError, match="colour"):
        validate(TargetSpec, {"colour": "black"}, "target.yaml")
    with pytest.raises(InputError, match="diameter_m"):
        validate(TargetSpec, {"diameter_m": -1.0}, "target.yaml")
    with pytest.raises(InputError, match="brighter"):
        validate(TargetSpec, {"line_reflectance": 0.01}, "target.yaml")


def test_line_fraction_matches_the_geometry() -> None:
    spec = TargetSpec()
    w, r = spec.line_width_m, spec.radius_m
    # two perpendicular bars of width w across a disc of radius r, the square counted once
    strip = 2 * (w / 2 * math.sqrt(r * r - w * w / 4) + r * r * math.asin(w / 2 / r))
    expected = (2 * strip - w * w) / (math.pi * r * r)
    assert spec.line_fraction_of_disc() == pytest.approx(expected, rel=0.01)


@settings(max_examples=15, deadline=None)
@given(size=st.integers(8, 120))
def test_template_covers_a_disc(size: int) -> None:
    spec = TargetSpec()
    image, coverage = template(spec, size, supersample=4)
    assert image.shape == coverage.shape == (size, size)
    assert coverage.sum() == pytest.approx(math.pi / 4 * size * size, rel=0.03 + 2.0 / size)
    # the crossing is white, a quadrant is black, a corner is background
    c = size // 2
    assert image[c, c] > 0.5 if size % 2 else image[c - 1:c + 1, c - 1:c + 1].mean() > 0.4
    q = int(size * 0.3)
    assert image[q, q] < 0.1
    assert image[0, 0] == pytest.approx(0.5)


@settings(max_examples=10, deadline=None)
@given(size=st.integers(10, 80))
def test_template_of_a_cross_is_symmetric_under_quarter_turns(size: int) -> None:
    image, _ = template(TargetSpec(), size)
    np.testing.assert_allclose(np.rot90(image), image, atol=1e-5)
    turned, _ = template(TargetSpec(), size, rotation_deg=90.0)
    np.testing.assert_allclose(turned, image, atol=0.02)


def test_template_rejects_bad_sizes() -> None:
    with pytest.raises(ValueError):
        template(TargetSpec(), 0)
    with pytest.raises(ValueError):
        template(TargetSpec(), 10, supersample=0)
