"""The loader's errors name the file and the field, on one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from config.compose import load_camera, load_mount
from config.errors import InputError, validate
from vision.camera import CameraModel


def test_shipped_defaults_load() -> None:
    camera = load_camera()
    assert camera.width == 640 and camera.height == 480
    assert camera.fx == pytest.approx(5.4208e-3 / 5.6e-6, rel=1e-3)
    assert load_mount().up_m == pytest.approx(1.5)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "camera.yaml"
    path.write_text(text, encoding="utf-8")
    return path


GOOD = "camera: {fx: 900, fy: 900, cx: 320, cy: 240, width: 640, height: 480}\n"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (GOOD.replace("fx: 900", "fx: -3"), "fx: Input should be greater than 0"),
        (GOOD.replace("fx: 900", "fx: .nan"), "fx: Input should be a finite number"),
        (GOOD.replace("fx: 900", "fx: abc"), "fx: Input should be a valid number"),
        (GOOD.replace("width: 640", "width: 640, wdith: 3"), "wdith: Unexpected keyword argument"),
        (GOOD.replace(", height: 480", ""), "height: Field required"),
        ("camera: {fx: 900\n", "invalid YAML at line"),
        ("lens: {}\n", "missing top-level section 'camera'"),
    ],
)
def test_bad_camera_yaml_is_one_line_naming_file_and_field(
        tmp_path: Path, text: str, expected: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_camera(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert expected in message


def test_missing_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read"):
        load_camera(tmp_path / "nope.yaml")


def test_nested_location_is_dotted() -> None:
    with pytest.raises(InputError, match=r"^problem.json: distortion\[1\]: "):
        validate(CameraModel, {"fx": 1, "fy": 1, "cx": 0, "cy": 0, "width": 2, "height": 2,
                               "distortion": [0, "x", 0, 0, 0]}, "problem.json")
