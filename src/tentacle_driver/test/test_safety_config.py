"""Pure rules and conversions, and the driver config file."""
import math
import shutil
from pathlib import Path

import pytest

from tentacle_driver import config, safety
from tentacle_driver import control_table as ct

REPO = Path(__file__).resolve().parents[3]
RIG = REPO / "config" / "driver" / "xm430_rig.yaml"


def test_clamp_and_overload_rules():
    assert safety.limit_overloaded(2.0, 1.0, +1) == 1.0    # no further winding
    assert safety.limit_overloaded(0.5, 1.0, +1) == 0.5    # relieving is allowed
    assert safety.limit_overloaded(-2.0, -1.0, -1) == -1.0
    assert safety.limit_overloaded(2.0, 1.0, 0) == 2.0
    assert safety.overload_direction(1.1, 1.0, 0) == 1
    assert safety.overload_direction(0.9, 1.0, 1) == 1     # hysteresis holds it
    assert safety.overload_direction(0.7, 1.0, 1) == 0
    assert safety.overload_direction(-1.5, 1.0, 0) == -1


def test_unit_conversions():
    # θ_A = direction (ticks - zero) 2π/4096
    assert safety.ticks_to_winch(1024 + 100, 100, 1) == pytest.approx(math.pi / 2)
    assert safety.ticks_to_winch(100 - 2048, 100, -1) == pytest.approx(math.pi)
    assert safety.winch_to_ticks(math.pi / 2, 100, -1) == 100 - 1024
    assert safety.winch_velocity(100, -1) == pytest.approx(-100 * 0.229 * 2 * math.pi / 60)
    spec = ct.model_spec("XM430-W350")
    current, torque = safety.winch_torque(-372, -1, spec)
    assert current == pytest.approx(-372 * 2.69e-3)
    assert torque == pytest.approx(372 * 2.69e-3 * 4.1 / 2.3)
    assert safety.clamp_goal_ticks(2_000_000) == 1_048_575
    # turn count lost at reboot: raw 1904 of a servo last seen at 6000 ticks is 6000
    assert 1904 + safety.unwrap_near(1904, 6000) == 6000
    assert 4000 + safety.unwrap_near(4000, 10) == -96
    assert ct.rad_s_to_velocity_units(ct.velocity_units_to_rad_s(123)) == pytest.approx(123)


def test_control_table_matches_manual_addresses():
    expect = {"Model Number": (0, 2), "Return Delay Time": (9, 1), "Operating Mode": (11, 1),
              "Current Limit": (38, 2), "Max Position Limit": (48, 4), "Min Position Limit": (52, 4),
              "Torque Enable": (64, 1), "Hardware Error Status": (70, 1), "Profile Acceleration": (108, 4),
              "Profile Velocity": (112, 4), "Goal Position": (116, 4), "Present Current": (126, 2),
              "Present Velocity": (128, 4), "Present Position": (132, 4), "Indirect Address 1": (168, 2),
              "Indirect Data 1": (224, 1), "Indirect Address 29": (578, 2), "Indirect Data 56": (661, 1)}
    for name, (addr, size) in expect.items():
        assert (ct.BY_NAME[name].address, ct.BY_NAME[name].size) == (addr, size), name
    assert ct.MODELS["XM430-W350"].model_number == 1020
    assert ct.describe_hardware_error(0x24) == "overheating error, overload error"


def test_rig_config_loads():
    cfg = config.load(RIG)
    assert cfg.ids == [1, 2] and cfg.baudrate == 1_000_000 and cfg.model == "XM430-W350"
    assert cfg.rate_hz == 100.0


@pytest.mark.parametrize("field, value, message", [
    ("baudrate", 12345, "baudrate: must be one of"),
    ("model", "AX-12", "model: unknown servo model"),
    ("on_shutdown", "explode", "on_shutdown: must be 'hold' or 'disable'"),
    ("return_delay_time_us", 3, "return_delay_time_us: must be an even"),
    ("rate_hz", "fast", r"rate_hz: must be a finite number > 0 and <= 1000 \(Hz\), got 'fast'"),
    ("winches", [{"id": 1, "zero_offset": 0, "direction": 2}], r"winches\[0\].direction: must be 1 or -1"),
    ("winches", [{"id": 1, "zero_offset": 0, "direction": 1}] * 2, "servo IDs must be distinct"),
])
def test_config_errors_name_the_field(field, value, message):
    import yaml
    data = yaml.safe_load(RIG.read_text())
    data[field] = value
    with pytest.raises(config.ConfigError, match=message):
        config.from_dict(data)


def test_save_zero_offsets_keeps_the_file(tmp_path):
    path = tmp_path / "rig.yaml"
    shutil.copy(RIG, path)
    before = path.read_text()
    config.save_zero_offsets(path, [1234, -77])
    after = path.read_text()
    assert config.load(path).with_zero_offsets([0, 0]) == config.load(RIG)
    assert [w.zero_offset for w in config.load(path).winches] == [1234, -77]
    assert [l for l in before.splitlines() if "zero_offset" not in l] == \
        [l for l in after.splitlines() if "zero_offset" not in l]  # comments and layout kept
    assert "# ticks at theta_A = 0" in after
    with pytest.raises(config.ConfigError, match="need 2 values"):
        config.save_zero_offsets(path, [1])


@pytest.mark.parametrize("text, problem", [
    (b"port: /dev/ttyUSB0\nwinches: [{id: 1\n", "not valid YAML: expected ',' or '}'"),
    (b"port:\n\t- 1\n", "not valid YAML: found character '\\t'"),
    (b"\xff\xfe\x00", "not a UTF-8 text file"),
])
def test_a_broken_config_file_is_one_config_error_line_naming_it(tmp_path, text, problem):
    path = tmp_path / "rig.yaml"
    path.write_bytes(text)
    with pytest.raises(config.ConfigError) as info:
        config.load(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and problem in message, message
