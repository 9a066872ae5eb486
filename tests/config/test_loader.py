"""The loader's errors name the file and the field, on one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from config.compose import load_camera, load_config, load_mount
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


def test_a_folder_composes_with_the_defaults_for_absent_files(tmp_path: Path) -> None:
    defaults = load_config()
    _write(tmp_path, GOOD)
    (tmp_path / "nav.yaml").write_text("nav: {source: encoders}\n", encoding="utf-8")
    composed = load_config(tmp_path)
    assert composed.camera.fx == 900 and defaults.camera.fx != 900
    assert composed.nav.source == "encoders" and defaults.nav.source == "ekf"
    assert composed.sim == defaults.sim and composed.detect == defaults.detect
    assert composed.controller == defaults.controller


def test_a_misnamed_file_in_a_config_folder_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "camara.yaml").write_text(GOOD, encoding="utf-8")
    with pytest.raises(InputError, match=r"camara\.yaml: not a configuration file"):
        load_config(tmp_path)
    with pytest.raises(InputError, match="not a configuration folder"):
        load_config(tmp_path / "absent")


def test_a_bad_file_in_a_config_folder_names_it(tmp_path: Path) -> None:
    (tmp_path / "sim.yaml").write_text("sim: {seed: x}\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"sim\.yaml: seed: "):
        load_config(tmp_path)
