"""Conversions between the model and ROS messages (node-only module: imports ROS messages).

* :func:`design_to_msg` / :func:`design_from_msg`: :class:`TendonDesign` <->
  ``tentacle_interfaces/msg/TendonDesign`` (fields under the same names, matrices
  flattened row-major, shapes in ``num_winches`` M and ``num_joints`` N).
* :func:`joint_state`: build the JointState of ``winch_commands``, ``winch_states`` or
  ``joint_states``.

SI units throughout: m, rad, rad/s, N m.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from sensor_msgs.msg import JointState
from tentacle_interfaces.msg import TendonDesign as TendonDesignMsg

from tentacle_model.names import winch_names
from tentacle_model.design import FIELDS, MAX_JOINTS, MAX_WINCHES, DesignError, TendonDesign

#: Fields flattened row-major in the message, and their shape in terms of (M, N).
_MATRIX_SHAPES = {
    "flexion_radii": lambda m, n: (m, n),
    "winch_radii": lambda m, n: (m,),
    "pre_elongation": lambda m, n: (n,),
    "link_lengths": lambda m, n: (n,),
    "joint_limits": lambda m, n: (n, 2),
    "winch_limits": lambda m, n: (m, 2),
}


def design_to_msg(design: TendonDesign, name: str = "") -> TendonDesignMsg:
    """The message form of ``design``, with its digest (:meth:`TendonDesign.digest`)."""
    msg = TendonDesignMsg()
    msg.name = name
    msg.digest = design.digest()
    msg.num_winches = design.num_winches
    msg.num_joints = design.num_joints
    for field in FIELDS:
        value = getattr(design, field)
        if field in _MATRIX_SHAPES:
            setattr(msg, field, value.ravel().tolist())
        else:
            setattr(msg, field, float(value))
    return msg


def design_from_msg(msg: TendonDesignMsg) -> TendonDesign:
    """The validated design a message carries.

    Raises:
        DesignError: naming the field and the rule: M or N < 1 or beyond the limits
            (M <= MAX_WINCHES, N <= MAX_JOINTS), an array whose length is
            not its shape's size for (M, N), a digest that does not match the fields (an
            empty digest is not checked), or any rule of :class:`TendonDesign`.
    """
    m, n = int(msg.num_winches), int(msg.num_joints)
    for field, count, most in (("num_winches", m, MAX_WINCHES), ("num_joints", n, MAX_JOINTS)):
        if count < 1:
            raise DesignError(f"{field}: must be >= 1, got {count}")
        if count > most:  # before any array is built from the message
            raise DesignError(f"{field}: must be <= {most} (TendonDesign's limit: M <= {MAX_WINCHES}, "
                              f"N <= {MAX_JOINTS}), got {count}")
    fields = {}
    for field in FIELDS:
        value = getattr(msg, field)
        if field in _MATRIX_SHAPES:
            shape = _MATRIX_SHAPES[field](m, n)
            size = math.prod(shape)
            if len(value) != size:
                raise DesignError(f"{field}: expected {size} values (shape {shape} row-major for "
                                  f"M={m}, N={n}), got {len(value)}")
            value = np.asarray(value, dtype=np.float64).reshape(shape)
        fields[field] = value
    design = TendonDesign.from_dict(fields)
    if msg.digest and msg.digest != design.digest():
        raise DesignError(f"digest: {msg.digest!r} does not match the fields (their digest is "
                          f"{design.digest()!r}); leave it empty or send TendonDesign.digest()")
    return design


def joint_state(stamp, names: Sequence[str], position, velocity=None, effort=None) -> JointState:
    """A JointState: positions in rad, velocities in rad/s, efforts in N m (omitted: empty)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    if velocity is not None:
        msg.velocity = [float(x) for x in velocity]
    if effort is not None:
        msg.effort = [float(x) for x in effort]
    return msg


def winch_command(winch_angles, stamp=None, names: Sequence[str] | None = None) -> JointState:
    """A ``winch_commands`` message for winch angles θ_A (M,) rad, named winch_1..winch_M.

    ``names`` overrides the names (e.g. another order: give the angles in that order).
    """
    angles = [float(x) for x in winch_angles]
    msg = joint_state(stamp if stamp is not None else JointState().header.stamp,
                      winch_names(len(angles)) if names is None else names, angles)
    return msg
