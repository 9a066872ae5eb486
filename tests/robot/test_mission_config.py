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
