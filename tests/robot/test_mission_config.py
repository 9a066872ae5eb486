"""The mission file: the shipped YAML states every default; bad fields are named."""

from __future__ import annotations

import pytest

from config.errors import InputError
from config.loader import default_path, load_yaml
from robot.mission_config import MissionConfig
from robot.mission_settings import apply_overrides, parse_override, settings_from_dict
from tools.run import load_settings


def test_shipped_mission_yaml_is_the_schema_default() -> None:
    assert load_yaml(MissionConfig, default_path("mission.yaml"), "mission") == MissionConfig()


def test_settings_round_trip_through_plain_data() -> None:
    settings = load_settings()
    again = settings_from_dict(settings.to_dict())
    assert again == settings


def test_overrides_parse_yaml_values_and_refuse_unknown_keys() -> None:
    data = load_settings().to_dict()
    out = apply_overrides(data, [parse_override("nav.ekf.gate.enabled=false"),
                                 parse_override("mission.max_views=3")])
    s = settings_from_dict(out)
    assert s.nav.ekf.gate.enabled is False and s.mission.max_views == 3
    with pytest.raises(InputError, match="nav.ekf.gat"):
        apply_overrides(data, [parse_override("nav.ekf.gat.enabled=false")])
    with pytest.raises(InputError, match="mission: max_views"):
        settings_from_dict(apply_overrides(data, [parse_override("mission.max_views=1")]))


def test_waypoint_mode_needs_waypoints(tmp_path) -> None:
    bad = tmp_path / "m.yaml"
    bad.write_text("mission:\n  baseline:\n    mode: waypoints\n")
    with pytest.raises(InputError, match="m.yaml: mission: baseline"):
        load_settings(mission_file=bad)


@pytest.mark.parametrize("text,field", [
    ("tolerance_m: '2.5'", "tolerance_m"),      # a string is not a number
    ("tolerance_m: yes", "tolerance_m"),        # nor a YAML boolean
    ("max_views: true", "max_views"),
    ("max_views: 3.0", "max_views"),            # nor 3.0 where an integer belongs
    ("failsafe: {gps_timeout_s: .nan}", "failsafe.gps_timeout_s"),
    ("report: {plot: 1}", "report.plot"),       # nor a number a boolean
])
def test_mission_yaml_is_validated_strictly_naming_file_and_field(tmp_path, text, field) -> None:
    folder = tmp_path / "robot"
    folder.mkdir()
    (folder / "mission.yaml").write_text(f"mission:\n  {text}\n")
    with pytest.raises(InputError) as err:
        load_settings(config_dir=folder)
    message = str(err.value)
    assert str(folder / "mission.yaml") in message and field in message
    assert "\n" not in message
    # the same in a MISSION.yaml given on the command line, and in --set
    mission_file = tmp_path / "m.yaml"
    mission_file.write_text(f"mission:\n  {text}\n")
    with pytest.raises(InputError, match=field.split(".")[-1]):
        load_settings(mission_file=mission_file)


def test_set_values_are_strict_too() -> None:
    with pytest.raises(InputError, match="--set: mission: tolerance_m"):
        load_settings(overrides=["mission.tolerance_m=true"])
    with pytest.raises(InputError, match="--set: mission: max_views"):
        load_settings(overrides=["mission.max_views=3.0"])
    assert load_settings(overrides=["mission.tolerance_m=3"]).mission.tolerance_m == 3.0


def test_config_dir_is_composed_by_config_compose(tmp_path) -> None:
    from config.compose import CONFIG_FILES, load_config

    assert "mission.yaml" in CONFIG_FILES
    folder = tmp_path / "robot"
    folder.mkdir()
    (folder / "mission.yaml").write_text("mission:\n  max_views: 3\n  mode: open_loop\n")
    (folder / "nav.yaml").write_text("nav:\n  source: gps_compass\n")
    settings = load_settings(config_dir=folder)
    assert settings.mission.max_views == 3 and settings.mission.mode == "open_loop"
    assert settings.nav.source == "gps_compass"
    assert load_config(folder).mission == settings.mission
    # a misspelt file is refused, not silently left at its default
    (folder / "misson.yaml").write_text("mission: {}\n")
    with pytest.raises(InputError, match="misson.yaml"):
        load_settings(config_dir=folder)
