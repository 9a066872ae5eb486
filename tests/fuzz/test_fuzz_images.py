"""Fuzz the image readers: `avloc detect` (both detectors), `calibrate focal` and
`calibrate chessboard` on generated images (any size from 1x1, grey / BGR / BGRA, 8 and
16 bit, PNG / JPEG / BMP / TIFF, flat, noise, a disc) and on their bytes mutated."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import fuzz_settings
from tests.fuzz.contract import run_main, violations
from tests.fuzz.strategies import bytes_mutation

# A hang guard per call on one hostile image (a call takes well under a second once the
# detector is compiled).
MAX_SECONDS = 60.0


@st.composite
def images(draw: st.DrawFn) -> bytes:
    h = draw(st.integers(1, 96))
    w = draw(st.integers(1, 128))
    channels = draw(st.sampled_from([1, 3, 4]))
    depth = draw(st.sampled_from([np.uint8, np.uint16]))
    ext = draw(st.sampled_from([".png", ".tiff", ".bmp", ".jpg"]))
    if ext in (".bmp", ".jpg"):
        depth = np.uint8
    if ext == ".jpg" and channels == 4:
        channels = 3
    top = 255 if depth == np.uint8 else 65535
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["flat", "noise", "disc"]))
    shape = (h, w) if channels == 1 else (h, w, channels)
    if kind == "flat":
        img = np.full(shape, draw(st.integers(0, top)), depth)
    elif kind == "noise":
        img = rng.integers(0, top + 1, shape).astype(depth)
    else:
        img = np.full(shape, int(0.8 * top), depth)
        r = draw(st.integers(1, max(1, min(h, w))))
        cv2.circle(img, (w // 2, h // 2), r, (0, 0, 0, top), -1)
    ok, data = cv2.imencode(ext, img)
    assert ok
    return data.tobytes()


def _check(argv: list[str], json_out: bool) -> None:
    out = run_main(argv)
    assert violations(out, json_out=json_out and out.code == 0) == [], out.stderr[-400:]
    assert out.seconds < MAX_SECONDS


@pytest.fixture(scope="module", autouse=True)
def _detector_compiled() -> None:
    """Compile the detector's kernels (or load them from numba's cache) before any timed
    call, so the guard times the call on its input and not the one-off compile: a cold
    compile is ~70 s of CPU on the CI machine (3 min wall under load), a cached load ~2 s,
    and whichever example ran first in a worker used to pay it."""
    from vision.detect import warm_up

    warm_up()


@pytest.fixture(scope="module")
def image_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("img") / "frame.img"


@fuzz_settings(10, 0.002)
@given(st.one_of(images(), images().flatmap(bytes_mutation)),
       st.sampled_from(["pattern", "hough"]))
def test_detect(image_path: Path, data: bytes, detector: str) -> None:
    image_path.write_bytes(data)
    _check(["detect", str(image_path), "--json", "--detector", detector], json_out=True)


@fuzz_settings(5, 0.001)
@given(st.one_of(images(), images().flatmap(bytes_mutation)))
def test_calibrate_focal(image_path: Path, data: bytes) -> None:
    image_path.write_bytes(data)
    _check(["calibrate", "focal", str(image_path), "--size-m", "1", "--distance-m", "20",
            "--json"], json_out=True)


@fuzz_settings(4, 0.001)
@given(st.one_of(images(), images().flatmap(bytes_mutation)))
def test_calibrate_chessboard(image_path: Path, data: bytes) -> None:
    image_path.write_bytes(data)
    _check(["calibrate", "chessboard", str(image_path), "--pattern", "4x3", "--square-m",
            "0.02", "--min-images", "1", "--json"], json_out=True)
