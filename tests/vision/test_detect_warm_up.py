"""vision.detect.warm_up: every compiled kernel of the detector is compiled by it, so no
real call compiles one later (inside a moving mission or a timed frame). From numba's
on-disk cache it costs ~1-2 s (a fresh checkout compiles for 30-60 s once)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import vision
from vision import detect_kernels
from vision.camera import CameraModel
from vision.detect import detect, track, warm_up
from vision.render import SceneOptions, facing_target, render_scene

CAM = CameraModel.from_focal_mm(5.4, 5.6, 640, 480)


def _dispatchers() -> dict[str, object]:
    return {name: k for name, k in vars(detect_kernels).items() if hasattr(k, "signatures")}


def _signatures() -> dict[str, set[str]]:
    return {name: {str(s) for s in k.signatures} for name, k in _dispatchers().items()}


@pytest.fixture(scope="module")
def warmed() -> None:
    warm_up()


def test_warm_up_compiles_every_exported_kernel(warmed: None) -> None:
    missing = [name for name in detect_kernels.__all__
               if not getattr(detect_kernels, name).signatures]
    assert missing == []
    assert set(detect_kernels.__all__) <= set(_dispatchers())


def _kernels_called_from(source: str) -> set[str]:
    """The detect_kernels names a module's source reaches: `from vision.detect_kernels
    import NAME` and `ALIAS.NAME` after `from vision import detect_kernels as ALIAS`."""
    tree = ast.parse(source)
    names, aliases = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "vision.detect_kernels":
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module == "vision":
            aliases |= {a.asname or a.name for a in node.names if a.name == "detect_kernels"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id in aliases:
            names.add(node.attr)
    return names


def test_every_kernel_a_detector_module_calls_is_exported() -> None:
    """A kernel called from Python but missing from __all__ would escape the warm-up."""
    kernels = set(_dispatchers())
    used: dict[str, str] = {}
    for path in sorted(Path(vision.__file__).parent.glob("*.py")):
        if path.stem != "detect_kernels":
            for name in _kernels_called_from(path.read_text()) & kernels:
                used[name] = path.stem
    assert len(used) >= 8, f"found only {sorted(used)}: this test looks in the wrong place"
    assert {name: mod for name, mod in used.items() if name not in detect_kernels.__all__} == {}


def test_real_calls_add_no_signature_after_warm_up(warmed: None) -> None:
    """Full-size frames (a 58 px and a 12 px disc at 640 x 480, oblique, high noise):
    detection, tracking's cheap check and its window search compile nothing new."""
    before = _signatures()
    rng = np.random.default_rng(5)
    options = SceneOptions(noise_sigma_dn=4.0, shot_noise=0.2, blur_sigma_px=0.8)
    for distance_m, obliquity_deg in ((16.5, 30.0), (80.0, 0.0)):
        pose, placement = facing_target(distance_m, obliquity_deg, roll_deg=10.0)
        image = render_scene(CAM, pose, placement, options, rng).image
        found = detect(image)
        assert found.found
        tracked = track(image, track(image).best)
        assert tracked.found
    assert _signatures() == before
