"""The simulated hardware of the sim node, with no ROS: winches that follow commands, and the chain.

Each :meth:`SimTentacle.advance` moves the winch angles θ_A towards the last accepted
command, at most ``max_winch_speed`` × dt (0: at once, like an ideal servo); the joint
angles θ_J are the exact equilibrium ``solve(design, θ_A)``. A winch commanded beyond what
the chain can follow stalls where the model saturates (``effective_winch_angles``), as a
real servo against a chain at its stops would. A command is checked and clamped by the
rules of :mod:`tentacle_model.commands` before it becomes the goal.
"""
from __future__ import annotations

import numpy as np

from tentacle_model.commands import clamp_to_limits, parse_winch_command
from tentacle_model.design import TendonDesign
from tentacle_model.equilibrium import solve
from tentacle_model.kinematics import forward_kinematics


class SimTentacle:
    """The simulated winches and chain of one design.

    Args:
        design: the hardware simulated.
        max_winch_speed: servo speed limit, rad/s; 0 moves the winches at once.
        winch_angles: (M,) starting winch angles θ_A, rad (default 0, the straight chain),
            clipped to the design's winch limits.
    """

    def __init__(self, design: TendonDesign, max_winch_speed: float = 0.0, winch_angles=None):
        self.design = design
        self.max_winch_speed = max_winch_speed
        start = np.zeros(design.num_winches) if winch_angles is None else np.asarray(winch_angles, float)
        self.winch_angles, _ = clamp_to_limits(start, design.winch_limits)
        self.target = self.winch_angles.copy()
        self.winch_velocity = np.zeros(design.num_winches)
        self._solved_for = ()  # winch angles (bytes) the current equilibrium holds for
        self.solves = 0  # counts changes of the equilibrium
        self._refresh()

    def command(self, winch_angles: np.ndarray) -> None:
        """Set the goal θ_A (M,), rad; it must already be checked and clamped."""
        self.target = np.array(winch_angles, dtype=np.float64)

    def command_message(self, names, positions) -> tuple[np.ndarray, list[int]]:
        """Make a ``winch_commands`` message's names and positions the goal, clamped to the limits.

        Returns:
            The requested θ_A (M,), rad, in winch order, and the indices that were clamped.

        Raises:
            CommandError: the command breaks a rule of :func:`parse_winch_command`; the goal
                is unchanged.
        """
        angles = parse_winch_command(names, positions, self.design.num_winches)
        clamped, which = clamp_to_limits(angles, self.design.winch_limits)
        self.command(clamped)
        return angles, which

    def with_design(self, design: TendonDesign) -> SimTentacle:
        """The same servos on new hardware (the online design swap).

        With as many winches as before, the winches stay where they are and keep their goal
        (both clipped to the new limits); otherwise they start straight at 0.
        """
        if design.num_winches != self.design.num_winches:
            return SimTentacle(design, self.max_winch_speed)
        new = SimTentacle(design, self.max_winch_speed, self.winch_angles)
        new.command(clamp_to_limits(self.target, design.winch_limits)[0])
        return new

    def advance(self, dt: float) -> None:
        """Move the winches for dt s towards the goal and settle the chain."""
        before = self.winch_angles
        step = self.target - before
        if self.max_winch_speed > 0:
            step = np.clip(step, -self.max_winch_speed * dt, self.max_winch_speed * dt)
        self.winch_angles = before + step
        self._refresh()
        self.winch_velocity = (self.winch_angles - before) / dt if dt > 0 else np.zeros_like(before)

    def _refresh(self) -> None:
        # Only a moved winch changes the equilibrium: a resting chain costs no solve.
        key = self.winch_angles.tobytes()
        if key in self._solved_for:
            self.winch_angles = self.equilibrium.effective_winch_angles
            return
        self.equilibrium = solve(self.design, self.winch_angles)
        # A saturated winch stalls: the servo cannot wind further than the chain gives.
        self.winch_angles = np.asarray(self.equilibrium.effective_winch_angles)
        self.points = forward_kinematics(self.equilibrium.joint_angles, self.design.link_lengths)
        self.solves += 1
        self._solved_for = (key, self.winch_angles.tobytes())

    @property
    def winch_torque(self) -> np.ndarray:
        """(M,) tendon tension × winch radius R^A, N m."""
        return np.asarray(self.equilibrium.tension) * self.design.winch_radii


def tendon_paths(design: TendonDesign, joint_angles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M, N + 1, 2) display path of each flexion tendon in the base frame, m.

    Tendon i leaves its winch behind the base and passes each joint j at R^F_ij to the
    left (+y side) of the chain; the path is for drawing only.

    Args:
        design: the hardware.
        joint_angles: (N,) θ_J, rad.
        points: (N + 1, 2) joints and tip in the base frame, m (:func:`forward_kinematics`).
    """
    heading = np.cumsum(joint_angles)
    normal = np.stack([-np.sin(heading), np.cos(heading)], -1)  # (N, 2), left of link j
    over = points[None, :-1, :] + design.flexion_radii[..., None] * normal[None]
    start = np.stack([np.full(design.num_winches, -0.02), design.flexion_radii[:, 0]], -1)
    return np.concatenate([start[:, None, :], over], 1)
