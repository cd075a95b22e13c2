"""The names of the chain's joints and winches in every message (pure: no imports).

Joints are ``joint_1``..``joint_N`` and winches ``winch_1``..``winch_M``: the ``name`` of
every JointState of the graph. The frames' names (``base``, ``link_j``, ``tip``) are
:mod:`tentacle_model.frames`'; the topics that carry them, :mod:`tentacle_interfaces.contract`.
"""
from __future__ import annotations


def joint_names(num_joints: int) -> list[str]:
    """``['joint_1', ..., 'joint_N']`` for N = ``num_joints``."""
    return [f"joint_{j + 1}" for j in range(num_joints)]


def winch_names(num_winches: int) -> list[str]:
    """``['winch_1', ..., 'winch_M']`` for M = ``num_winches``."""
    return [f"winch_{i + 1}" for i in range(num_winches)]
