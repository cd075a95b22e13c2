"""The driver's safety rules and unit conversions as plain functions (no I/O, no ROS).

What a valid ``winch_commands`` message is, and the clamp to the winch limits, are the
contract's (:func:`tentacle_model.commands.parse_winch_command`, ``clamp_to_limits``),
shared with the sim node.

Winch angle θ_A (rad) of a servo: θ_A = direction (ticks − zero_offset) 2π/4096, with
``ticks`` the servo's position made continuous across reboots (see :func:`unwrap_near`).
"""
from __future__ import annotations

from . import control_table as ct


def limit_overloaded(target: float, present: float, overload_direction: int) -> float:
    """Refuse to wind further against an overloaded tendon.

    ``overload_direction`` is +1 when the winch torque is above the limit in the
    winding (+θ_A) sense, -1 in the unwinding sense, 0 when not overloaded. Moving the
    other way (relieving the tendon) stays allowed.
    """
    if overload_direction > 0:
        return min(target, present)
    if overload_direction < 0:
        return max(target, present)
    return target


def overload_direction(winch_torque: float, limit_torque: float, previous: int, release: float = 0.8) -> int:
    """Overload state from the winch torque (N m) with hysteresis: set above the limit,
    cleared once below ``release`` x the limit."""
    if abs(winch_torque) > limit_torque:
        return 1 if winch_torque > 0 else -1
    if previous and abs(winch_torque) > release * limit_torque and (winch_torque > 0) == (previous > 0):
        return previous
    return 0


def unwrap_near(raw_ticks: int, reference_ticks: float) -> int:
    """The turn offset (a multiple of 4096 ticks) that puts ``raw_ticks`` nearest ``reference_ticks``.

    After a power-up or reboot an XM430 in extended position mode reports its angle
    within one turn: the turn count is lost. Assuming the winch moved less than half a
    turn since ``reference_ticks`` was true, ``raw + offset`` is the continuous angle.
    """
    return ct.TICKS_PER_REV * round((reference_ticks - raw_ticks) / ct.TICKS_PER_REV)


def ticks_to_winch(ticks: float, zero_offset: float, direction: int) -> float:
    """θ_A, rad, of a continuous servo position (ticks)."""
    return direction * ct.ticks_to_rad(ticks - zero_offset)


def winch_to_ticks(angle: float, zero_offset: float, direction: int) -> int:
    """Servo position (continuous ticks, rounded) for θ_A (rad)."""
    return int(round(zero_offset + direction * ct.rad_to_ticks(angle)))


def clamp_goal_ticks(ticks: int) -> int:
    """Keep a Goal Position inside the extended-mode range (+-256 turns)."""
    return max(-ct.EXTENDED_POSITION_RANGE, min(ct.EXTENDED_POSITION_RANGE, int(ticks)))


def winch_velocity(units: int, direction: int) -> float:
    """Present Velocity units (0.229 rev/min) -> winch rad/s."""
    return direction * ct.velocity_units_to_rad_s(units)


def winch_torque(current_units: int, direction: int, spec: ct.ModelSpec) -> tuple[float, float]:
    """Present Current units -> (motor current A, winch torque N m towards winding).

    Torque = direction x current x k_t, the model's linear torque constant (stall torque
    over stall current, see :class:`control_table.ModelSpec`).
    """
    current = current_units * spec.current_unit_a
    return current, direction * current * spec.torque_constant_nm_per_a
