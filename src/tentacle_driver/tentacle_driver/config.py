"""The driver's configuration file (``config/driver/xm430_rig.yaml``): find, load, check,
and the homing override (the zero offsets ``~/home`` measured).

Units: SI (rad, rad/s, rad/s^2, A, s) except where a field says ticks (encoder counts,
4096 a turn) or µs. The winch limits are not here: they come from the design file named
by ``design`` (its ``winch_limits``), the one source the sim and the driver share.

Finding files (:func:`resolve`, :func:`resolve_design`): :func:`tentacle_model.paths.resolve_input`,
i.e. a relative path from the working directory, then from the share directory that ships
it (``tentacle_driver`` for the config, ``tentacle_model`` for its ``design``).

Homing never edits the config (after an install it is in a read-only share directory):
:func:`save_homing` writes the zero offsets to :func:`homing_file`,
``$TENTAMORPH_HOME/driver/<config stem>.homing.yaml`` (default
``${ROS_HOME:-~/.ros}/tentamorph/driver/``), and :func:`load_homed` reads the config with
that file on top. Precedence, lowest first: the config file, the homing file's
``zero_offset`` values, the driver node's ``port`` / ``baudrate`` / ``design_file``
parameters. Delete the homing file to go back to the config's zero offsets.
"""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import yaml

from tentacle_model.checks import check_number
from tentacle_model.paths import DEFAULT_DRIVER, DESIGNS, DRIVER, InputNotFoundError, resolve_input, user_output_dir
from tentacle_model.yamlfile import read_yaml

from . import control_table as ct


class ConfigError(ValueError):
    """A bad driver configuration; the message names the field and the rule."""


@dataclasses.dataclass(frozen=True)
class WinchConfig:
    """One winch servo.

    Attributes:
        servo_id: Dynamixel ID.
        zero_offset: ticks where θ_A = 0 (tendon just taut, chain straight), written by homing.
        direction: +1 if positive servo ticks wind the tendon, -1 if they unwind it.
    """

    servo_id: int
    zero_offset: int
    direction: int


@dataclasses.dataclass(frozen=True)
class DriverConfig:
    """Everything the driver needs about the bus and its servos (see the YAML's comments)."""

    port: str
    baudrate: int
    model: str
    design: str
    rate_hz: float
    usb_latency_timer_ms: float
    return_delay_time_us: int
    profile_velocity: float
    profile_acceleration: float
    current_limit: float
    overload_current: float
    operating_mode: str
    tension_limit: float
    bus_watchdog: float
    command_timeout: float
    on_shutdown: str
    offline_after_failures: int
    reconnect_period: float
    fast_sync_read: str
    winches: tuple

    @property
    def ids(self) -> list[int]:
        return [w.servo_id for w in self.winches]

    @property
    def num_winches(self) -> int:
        return len(self.winches)

    def with_overrides(self, **changes) -> "DriverConfig":
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v not in (None, "", 0)})

    def with_zero_offsets(self, offsets) -> "DriverConfig":
        return dataclasses.replace(self, winches=tuple(
            dataclasses.replace(w, zero_offset=int(z)) for w, z in zip(self.winches, offsets)))


_FIELDS = {  # yaml key -> (attribute, type)
    "port": ("port", str), "baudrate": ("baudrate", int), "model": ("model", str),
    "design": ("design", str), "rate_hz": ("rate_hz", float),
    "usb_latency_timer_ms": ("usb_latency_timer_ms", float),
    "return_delay_time_us": ("return_delay_time_us", int),
    "profile_velocity_rad_s": ("profile_velocity", float),
    "profile_acceleration_rad_s2": ("profile_acceleration", float),
    "current_limit_a": ("current_limit", float), "overload_current_a": ("overload_current", float),
    "operating_mode": ("operating_mode", str), "tension_limit_n": ("tension_limit", float),
    "bus_watchdog_s": ("bus_watchdog", float),
    "command_timeout_s": ("command_timeout", float), "on_shutdown": ("on_shutdown", str),
    "offline_after_failures": ("offline_after_failures", int),
    "reconnect_period_s": ("reconnect_period", float), "fast_sync_read": ("fast_sync_read", str),
}


# yaml key -> the bounds of a number field (tentacle_model.checks); a field not here has only
# its type checked, or a rule that is no plain range (see _check)
_RANGES = {
    "rate_hz": dict(positive=True, maximum=1000, unit="Hz"),
    "usb_latency_timer_ms": dict(positive=True, maximum=255, unit="ms"),
    "return_delay_time_us": dict(minimum=0, maximum=508, unit="µs"),
    "profile_velocity_rad_s": dict(unit="rad/s"), "profile_acceleration_rad_s2": dict(unit="rad/s^2"),
    "current_limit_a": dict(unit="A"), "overload_current_a": dict(positive=True, unit="A"),
    "tension_limit_n": dict(positive=True, unit="N"),
    # Bus Watchdog(98) counts 20 ms units, 1..127; 0 leaves it off
    "bus_watchdog_s": dict(minimum=0, maximum=127 * ct.BUS_WATCHDOG_UNIT_S, unit="s"),
    "command_timeout_s": dict(positive=True, unit="s"), "offline_after_failures": dict(minimum=1),
    "reconnect_period_s": dict(positive=True, unit="s"),
}


def _number(key, value):
    return check_number(key, value, _FIELDS[key][1], error=ConfigError, **_RANGES.get(key, {}))


def _zero_offset(field, value):
    return check_number(field, value, int, minimum=-ct.EXTENDED_POSITION_RANGE, maximum=ct.EXTENDED_POSITION_RANGE,
                        unit="ticks", error=ConfigError)


def from_dict(data: dict, source: str = "config") -> DriverConfig:
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_FIELDS) - {"winches"})
    missing = sorted(set(_FIELDS) - set(data)) + ([] if "winches" in data else ["winches"])
    if unknown:
        raise ConfigError(f"{source}: unknown field(s) {unknown}; known: {sorted(_FIELDS) + ['winches']}")
    if missing:
        raise ConfigError(f"{source}: missing field(s) {missing}")
    values = {}
    for key, (attr, kind) in _FIELDS.items():
        value = data[key]
        if kind is str:
            if not isinstance(value, str) or not value:
                raise ConfigError(f"{key}: must be a non-empty string, got {value!r}")
            values[attr] = value
        else:
            values[attr] = _number(key, value)
    cfg_winches = data["winches"]
    if not isinstance(cfg_winches, list) or not cfg_winches:
        raise ConfigError("winches: must be a non-empty list of {id, zero_offset, direction}")
    winches = []
    for k, w in enumerate(cfg_winches):
        where = f"winches[{k}]"
        if not isinstance(w, dict) or set(w) != {"id", "zero_offset", "direction"}:
            raise ConfigError(f"{where}: must have exactly the keys id, zero_offset, direction; got {w!r}")
        servo_id = check_number(f"{where}.id", w["id"], int, minimum=0, maximum=252, error=ConfigError)
        zero = _zero_offset(f"{where}.zero_offset", w["zero_offset"])
        direction = check_number(f"{where}.direction", w["direction"], int, error=ConfigError)
        if direction not in (1, -1):
            raise ConfigError(f"{where}.direction: must be 1 or -1, got {direction}")
        winches.append(WinchConfig(servo_id, zero, direction))
    ids = [w.servo_id for w in winches]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"winches: servo IDs must be distinct, got {ids}")
    cfg = DriverConfig(winches=tuple(winches), **values)
    _check(cfg)
    return cfg


def _check(c: DriverConfig):
    # also for a config with the node's overrides, which from_dict did not see
    for key, (attr, kind) in _FIELDS.items():
        if kind is not str:
            _number(key, getattr(c, attr))
    if c.baudrate not in ct.BAUD_RATES.values():
        raise ConfigError(f"baudrate: must be one of {sorted(ct.BAUD_RATES.values())}, got {c.baudrate}")
    if c.model not in ct.MODELS:
        raise ConfigError(f"model: unknown servo model {c.model!r}; known: {sorted(ct.MODELS)}")
    # rules beyond a range: the servo takes 2 µs steps, and the profile and current limits are
    # bounds of the servo's registers, in its units
    rules = [
        ("return_delay_time_us", c.return_delay_time_us % 2 == 0, "must be an even number of µs in 0..508"),
        ("profile_velocity_rad_s", 0 < ct.rad_s_to_velocity_units(c.profile_velocity) <= 1023,
         "must be > 0 and at most the servo's Velocity Limit range (1023 x 0.229 rpm = 24.5 rad/s)"),
        ("profile_acceleration_rad_s2", 0 < ct.rad_s2_to_acceleration_units(c.profile_acceleration) <= 32767,
         "must be > 0 and at most 32767 x 214.577 rev/min^2"),
        ("current_limit_a", 0 < c.current_limit <= 1193 * ct.model_spec(c.model).current_unit_a,
         "must be > 0 and at most 1193 x 2.69 mA = 3.21 A"),
        ("operating_mode", c.operating_mode in ct.WINCH_MODES,
         f"must be one of {sorted(ct.WINCH_MODES)}"),
        ("bus_watchdog_s", c.bus_watchdog == 0 or c.bus_watchdog >= ct.BUS_WATCHDOG_UNIT_S,
         "must be 0 (off) or at least 0.02 (one 20 ms unit of Bus Watchdog(98))"),
        ("on_shutdown", c.on_shutdown in ("hold", "disable"), "must be 'hold' or 'disable'"),
        ("fast_sync_read", c.fast_sync_read in ("auto", "on", "off"), "must be 'auto', 'on' or 'off'"),
    ]
    for key, ok, rule in rules:
        if not ok:
            raise ConfigError(f"{key}: {rule}, got {getattr(c, _FIELDS[key][0])!r}")


def goal_current_a(c: DriverConfig, winch_radius: float) -> float:
    """Goal Current(102) that caps a winch's tendon tension at ``tension_limit_n``, A.

    τ = T_max R^A at the drum (``winch_radius`` R^A, m), so I = T_max R^A / k_t with the
    model's torque constant k_t (N m/A; good to about 20 %, hence the software overload
    rule below it). Raises ConfigError when that current is not between the software rule's
    ``overload_current_a`` (which must act first) and ``current_limit_a`` (the register's bound).
    """
    spec = ct.model_spec(c.model)
    current = c.tension_limit * winch_radius / spec.torque_constant_nm_per_a
    if not c.overload_current <= current <= c.current_limit:
        raise ConfigError(
            f"tension_limit_n: {c.tension_limit:g} N on a {winch_radius * 1e3:g} mm winch needs a Goal Current of "
            f"{current:.3f} A; the rule is overload_current_a ({c.overload_current:g} A) <= it <= current_limit_a "
            f"({c.current_limit:g} A)")
    return current


def load(path: str | Path) -> DriverConfig:
    path = Path(path)
    data = read_yaml(path, "config", ConfigError)  # from_dict checks it is a mapping
    try:
        return from_dict(data, str(path))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


_ZERO_LINE = re.compile(r"^(\s*(?:-\s+)?zero_offset:\s*)(-?\d+)(.*)$")


def save_zero_offsets(path: str | Path, offsets) -> None:
    """Write new ``zero_offset`` values (ticks, winch order) into the YAML file in place.

    Only the numbers on the ``zero_offset:`` lines change, so comments and layout stay;
    the result is read back and must equal the old file with the new zeros, otherwise
    nothing is written.
    """
    path = Path(path)
    old = load(path)
    offsets = [int(z) for z in offsets]
    if len(offsets) != old.num_winches:
        raise ConfigError(f"zero_offset: need {old.num_winches} values, got {len(offsets)}")
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    k = 0
    for n, line in enumerate(lines):
        m = _ZERO_LINE.match(line.rstrip("\n"))
        if m and k < len(offsets):
            lines[n] = f"{m.group(1)}{offsets[k]}{m.group(3)}" + ("\n" if line.endswith("\n") else "")
            k += 1
    new_text = "".join(lines)
    expected = old.with_zero_offsets(offsets)
    if k != len(offsets) or from_dict(yaml.safe_load(new_text), str(path)) != expected:
        raise ConfigError(f"{path}: could not update the zero_offset lines in place "
                          f"(expected one 'zero_offset: <int>' line per winch)")
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(new_text, encoding="utf-8")
    tmp.replace(path)


DEFAULT_CONFIG = DEFAULT_DRIVER  # config/driver/xm430_rig.yaml, shipped in the tentacle_driver share


def resolve(value: str | Path, field: str = "config") -> Path:
    """The driver config file ``value`` names (module docstring); ConfigError naming ``field``."""
    try:
        return resolve_input(value, *DRIVER, field=field, accept=Path.is_file)
    except InputNotFoundError as exc:
        raise ConfigError(str(exc)) from None


def resolve_design(value: str | Path, field: str = "design") -> Path:
    """The design file a config's ``design`` (or a ``design_file`` parameter) names."""
    try:
        return resolve_input(value, *DESIGNS, field=field, accept=Path.is_file)
    except InputNotFoundError as exc:
        raise ConfigError(str(exc)) from None


def homing_file(config_path: str | Path) -> Path:
    """Where the zero offsets homed for the config ``config_path`` are kept (module docstring)."""
    return user_output_dir("driver") / f"{Path(config_path).stem}.homing.yaml"


def save_homing(config_path: str | Path, cfg: DriverConfig, offsets) -> Path:
    """Write ``offsets`` (ticks, winch order of ``cfg``) to :func:`homing_file`; returns its path."""
    offsets = [int(z) for z in offsets]
    if len(offsets) != cfg.num_winches:
        raise ConfigError(f"zero_offset: need {cfg.num_winches} values, got {len(offsets)}")
    path = homing_file(config_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"config": str(config_path),
            "winches": [{"id": w.servo_id, "zero_offset": z} for w, z in zip(cfg.winches, offsets)]}
    text = ("# Zero offsets (ticks at theta_A = 0: tendons just taut, chain straight) written by the\n"
            "# driver's ~/home; loaded on top of the config named below. Delete to use the config's.\n"
            + yaml.safe_dump(data, sort_keys=False))
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


def load_homed(config_path: str | Path) -> tuple[DriverConfig, Path | None]:
    """The config at ``config_path`` with its homing file's zero offsets on top, and that
    file's path (None when there is none). A homing file for other servo IDs is a ConfigError."""
    cfg = load(config_path)
    path = homing_file(config_path)
    if not path.is_file():
        return cfg, None
    data = read_yaml(path, "homing file", ConfigError)
    winches = data.get("winches") if isinstance(data, dict) else None
    if not isinstance(winches, list) or not all(isinstance(w, dict) and set(w) == {"id", "zero_offset"}
                                                for w in winches):
        raise ConfigError(f"homing file {path}: winches: must be a list of {{id, zero_offset}}; "
                          f"home again or delete the file")
    ids = [w["id"] for w in winches]
    if ids != cfg.ids:
        raise ConfigError(f"homing file {path}: winches: servo IDs {ids} differ from the config's {cfg.ids} "
                          f"({config_path}); home again or delete the file")
    zeros = [_zero_offset(f"homing file {path}: winches[{k}].zero_offset", w["zero_offset"])
             for k, w in enumerate(winches)]
    return cfg.with_zero_offsets(zeros), path
