"""The rules of a winch command (pure: numpy only).

The sim and the driver accept exactly the commands :func:`parse_winch_command` accepts
(names from :func:`tentacle_model.names.winch_names`) and clip them with
:func:`clamp_to_limits`, so no unchecked number reaches the model or a motor.
"""
from __future__ import annotations

import math

import numpy as np

from .names import winch_names


class CommandError(ValueError):
    """A winch command that must not reach the model or a motor; the message names the
    field and the rule it breaks."""


def parse_winch_command(names, positions, num_winches: int) -> np.ndarray:
    """Winch angles θ_A (M,) in rad, in winch order, from a command's names and positions.

    The names must be exactly ``winch_1``..``winch_M`` once each, in any order (positions
    are mapped by name), or empty with exactly M positions in winch order. Every position
    must be finite. Velocity and effort of a command are not used.

    Raises:
        CommandError: naming the field and the rule the command breaks.
    """
    expected = winch_names(num_winches)
    names, positions = list(names), list(positions)
    if not names:
        if len(positions) != num_winches:
            raise CommandError(f"winch_commands: position must have {num_winches} values (one per winch, "
                               f"in order) when name is empty, got {len(positions)}")
        by_name = dict(zip(expected, positions))
    else:
        if len(names) != len(positions):
            raise CommandError(f"winch_commands: name has {len(names)} entries but position has "
                               f"{len(positions)}; they must match")
        if sorted(names) != sorted(expected):
            raise CommandError(f"winch_commands: name must list {expected} once each (any order), got {names}")
        by_name = dict(zip(names, positions))
    angles = np.array([float(by_name[n]) for n in expected])
    bad = [n for n, v in zip(expected, angles) if not math.isfinite(v)]
    if bad:
        raise CommandError(f"winch_commands: position of {', '.join(bad)} is not finite "
                           f"({', '.join(str(by_name[n]) for n in bad)}); every position must be finite")
    return angles


def clamp_to_limits(winch_angles, winch_limits) -> tuple[np.ndarray, list[int]]:
    """Winch angles (M,) rad clipped to ``winch_limits`` (M, 2) rad, and the indices clipped."""
    angles = np.asarray(winch_angles, dtype=np.float64)
    limits = np.asarray(winch_limits, dtype=np.float64)
    clamped = np.clip(angles, limits[:, 0], limits[:, 1])
    return clamped, np.flatnonzero(clamped != angles).tolist()
