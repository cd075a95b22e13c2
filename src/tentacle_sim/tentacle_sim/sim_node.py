"""The simulated tentacle: a drop-in for the winch driver plus the camera.

``ros2 run tentacle_sim sim_node --ros-args -r __ns:=/tentacle`` speaks the topic
contract (:mod:`tentacle_interfaces.contract`) exactly as the rig does: it takes
``winch_commands`` and publishes ``winch_states`` and ``joint_states`` (the driver's and the
tracker's topics), ``end_effector`` and ``markers`` at ``publish_rate``, and the design
it simulates on the latched ``design`` topic. The service ``set_design`` swaps the design
while running (the paper's online hardware update).

Physics (pure, :class:`tentacle_sim.sim_chain.SimTentacle`): each tick the winch angles
θ_A move towards the last valid command, at most ``max_winch_speed`` × dt (0: at once, like
an ideal servo); the joint angles θ_J are the exact equilibrium ``solve(design, θ_A)``. A
winch commanded beyond what the chain can follow stalls where the model saturates
(``effective_winch_angles``), as a real servo against a chain at its stops would. This
module is the ROS adapter around it.

Parameters (read-only, validated at start; a bad one stops the node with a message
naming it and exit code 1):

* ``design_file`` (str): design YAML. Relative paths are looked up in the working
  directory, then in this package's share directory, which installs the shipped
  ``config/designs`` (:func:`tentacle_model.paths.resolve_input`).
  Default ``config/designs/paper_initial.yaml``.
* ``publish_rate`` (Hz, > 0, <= 10000): rate of every state topic. Default 100.
* ``max_winch_speed`` (rad/s, >= 0): servo speed limit, 0 = none. Default 0.
* ``angle_noise_std`` (rad, >= 0): Gaussian noise on the published joint and winch angles.
* ``position_noise_std`` (m, >= 0): Gaussian noise on the published end effector.
* ``seed`` (int, >= 0): seed of the noise generator. Default 0.

A bad command (wrong names or length, NaN or inf) is dropped and one beyond the
``winch_limits`` is clamped, each with a throttled warning: nothing unchecked reaches the
model. No state topic ever carries a non-finite number: a ``joint_states``,
``winch_states`` or ``end_effector`` message holding one is not published (an error naming
the topic, at most one per second per topic, counts them). All callbacks run on one
single-threaded executor, so a design swap never interleaves with a tick or a command.
Frames (:mod:`tentacle_ros.chain_tf`): every tick also sends the noise-free chain on
``/tf`` (base -> link_1 .. link_N -> tip, :mod:`tentacle_model.frames`), and the design's
URDF (:mod:`tentacle_model.urdf`) is latched on ``robot_description``, again after each
``set_design``.
Another node publishing ``joint_states``,
``winch_states``, ``end_effector`` or ``design`` in the same namespace is logged as a
warning naming the topic and that node (graph checked every 0.5 s), and its leaving too.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import Point, PointStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from tentacle_interfaces import contract
from tentacle_interfaces.msg import TendonDesign as TendonDesignMsg
from tentacle_interfaces.srv import SetDesign
from visualization_msgs.msg import Marker, MarkerArray

from tentacle_model.commands import CommandError
from tentacle_model.design import DesignError, TendonDesign
from tentacle_model.frames import BASE_FRAME
from tentacle_model.names import joint_names, winch_names
from tentacle_model.paths import DEFAULT_DESIGN, DESIGNS, InputNotFoundError, resolve_input
from tentacle_ros.chain_tf import ChainTf
from tentacle_ros.convert import design_from_msg, design_to_msg
from tentacle_ros.node_main import DropLog, all_finite, spin_node
from tentacle_ros.params import ParameterError, declare
from tentacle_ros.topic_owner import TopicOwner
from .sim_chain import SimTentacle, tendon_paths

MAX_RATE = 10000.0  # Hz: far beyond what an rclpy timer ticks (see bench/bench_sim_node.py)
WARN_PERIOD = 1.0  # s between repeated warnings of one kind
TAUT = 1e-9  # m: a tendon with less slack than this is drawn taut


def _marker(header, ns, kind, color, size, points=0, id=0) -> Marker:
    m = Marker(header=header, ns=ns, id=id, type=kind, action=Marker.ADD, color=color,
               points=[Point() for _ in range(points)])
    m.scale.x = m.scale.y = m.scale.z = size
    m.pose.orientation.w = 1.0
    return m


def _move(points: list[Point], xy: np.ndarray) -> None:
    for p, (x, y) in zip(points, xy.tolist()):
        p.x, p.y = x, y


class ChainMarkers:
    """The ``markers`` of one design in frame base, built once and moved in place.

    The chain is a LINE_STRIP through the joints and the tip, the joints a SPHERE_LIST,
    each flexion tendon a LINE_STRIP (red taut, grey slack: slack < 1 nm counts as taut),
    and the goal, once one is known, a green SPHERE. Every marker shares ``header``.
    """

    TAUT = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0)
    SLACK = ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.6)

    def __init__(self, design: TendonDesign, header: Header):
        n, m = design.num_joints, design.num_winches
        self.chain = _marker(header, "chain", Marker.LINE_STRIP, ColorRGBA(r=0.2, g=0.4, b=1.0, a=1.0),
                             0.008, n + 1)
        self.joints = _marker(header, "joints", Marker.SPHERE_LIST, ColorRGBA(r=0.1, g=0.1, b=0.1, a=1.0),
                              0.018, n)
        self.tendons = [_marker(header, "tendons", Marker.LINE_STRIP, self.SLACK, 0.003, n + 1, i)
                        for i in range(m)]
        self.goal = _marker(header, "goal", Marker.SPHERE, ColorRGBA(r=0.1, g=0.8, b=0.2, a=1.0), 0.02)
        self.clear = Marker(header=header, action=Marker.DELETEALL)

    def message(self, sim: SimTentacle, goal: PointStamped | None, clear: bool) -> MarkerArray:
        """The markers of ``sim``'s state; ``clear`` first deletes those of an older design."""
        _move(self.chain.points, sim.points)
        _move(self.joints.points, sim.points[:-1])
        paths = tendon_paths(sim.design, np.asarray(sim.equilibrium.joint_angles), sim.points)
        for tendon, path, slack in zip(self.tendons, paths, np.asarray(sim.equilibrium.slack).tolist()):
            _move(tendon.points, path)
            tendon.color = self.TAUT if slack < TAUT else self.SLACK
        out = ([self.clear] if clear else []) + [self.chain, self.joints, *self.tendons]
        if goal is not None:
            self.goal.pose.position = goal.point
            out.append(self.goal)
        return MarkerArray(markers=out)


class SimNode(Node):
    """The ROS shell around :class:`SimTentacle`; raises ParameterError on a bad parameter."""

    def __init__(self):
        super().__init__("sim_node")
        design_file = declare(self, "design_file", DEFAULT_DESIGN, (
            "design YAML file (working directory first, then the tentacle_model share)"))
        if not design_file:
            raise ParameterError(f"design_file: must be a path to a design YAML file, got {design_file!r}")
        try:  # the module docstring's rule: tentacle_model.paths
            path = resolve_input(design_file, *DESIGNS, field="design_file", accept=Path.is_file)
        except InputNotFoundError as exc:
            raise ParameterError(str(exc)) from None
        try:
            design = TendonDesign.from_yaml(path)
        except (DesignError, OSError, ValueError) as exc:
            raise ParameterError(f"design_file: {exc}") from None
        self.publish_rate = declare(self, "publish_rate", 100.0, "rate of the state topics", unit="Hz",
                                    positive=True, maximum=MAX_RATE)
        max_speed = declare(self, "max_winch_speed", 0.0, "winch speed limit (0 = no limit)", unit="rad/s",
                            minimum=0.0)
        self.angle_noise_std = declare(self, "angle_noise_std", 0.0, "noise of the published joint angles, "
                                       "standard deviation", unit="rad", minimum=0.0)
        self.position_noise_std = declare(self, "position_noise_std", 0.0, "noise of the published end "
                                          "effector position, standard deviation", unit="m", minimum=0.0)
        seed = declare(self, "seed", 0, "seed of the measurement noise", minimum=0)
        self.rng = np.random.default_rng(seed)

        self.sim = SimTentacle(design, max_speed)
        self.design_name = path.stem
        self.goal: PointStamped | None = None
        self._clear_markers = False
        self._rejected = 0
        self._drops = DropLog(self.get_logger())
        self._last_tick = None
        # Messages are rebuilt only when the state they show changes; every tick restamps
        # them through these shared headers (a 1 kHz tick has no time to spare).
        self._header = Header(frame_id=BASE_FRAME)
        self._joint_header = Header()
        self._shown = None
        self._js = JointState(header=self._joint_header)
        self._ws = JointState(header=self._joint_header)
        self._ee = PointStamped(header=self._header)
        self._markers = MarkerArray()
        self._chain_markers = ChainMarkers(design, self._header)

        pub = {name: self.create_publisher(_msg_type(name), name, contract.qos_profile(name))
               for name in ("winch_states", "joint_states", "end_effector", "markers", "design")}
        self._pub = pub
        self._tf = ChainTf(self)  # /tf of the noise-free chain, robot_description of the design
        # Another source of these in this namespace (a second sim, the camera) is warned about.
        self._owner = TopicOwner(self, ("joint_states", "winch_states", "end_effector", "design"))
        self.create_subscription(JointState, "winch_commands", self._on_command,
                                 contract.qos_profile("winch_commands"))
        self.create_subscription(PointStamped, "goal", self._on_goal, contract.qos_profile("goal"))
        self.create_service(SetDesign, "set_design", self._on_set_design)
        self._publish_design()
        self.create_timer(1.0 / self.publish_rate, self._tick)
        self.get_logger().info(
            f"simulating {self.design_name} (M={design.num_winches}, N={design.num_joints}, "
            f"digest {design.digest()[:12]}) at {self.publish_rate:g} Hz, "
            f"max winch speed {max_speed:g} rad/s, noise {self.angle_noise_std:g} rad / "
            f"{self.position_noise_std:g} m")

    # --- callbacks --------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        try:
            angles, which = self.sim.command_message(msg.name, msg.position)
        except CommandError as exc:
            self._rejected += 1
            self.get_logger().warning(f"winch_commands rejected ({self._rejected} so far), the winches "
                                      f"keep their last goal: {exc}", throttle_duration_sec=WARN_PERIOD)
            return
        if which:
            names = [winch_names(angles.size)[i] for i in which]
            self.get_logger().warning(
                f"winch_commands: {names} beyond winch_limits, clamped: {angles[which].tolist()} -> "
                f"{self.sim.target[which].tolist()} rad", throttle_duration_sec=WARN_PERIOD)

    def _on_goal(self, msg: PointStamped) -> None:
        p = msg.point
        if msg.header.frame_id not in ("", BASE_FRAME) or not all(
                math.isfinite(v) for v in (p.x, p.y, p.z)):
            self.get_logger().warning(f"goal ignored: must be finite and in frame "
                                      f"'{BASE_FRAME}', got frame {msg.header.frame_id!r} "
                                      f"({p.x}, {p.y}, {p.z})", throttle_duration_sec=WARN_PERIOD)
            return
        self.goal = msg

    def _on_set_design(self, request, response):
        try:
            design = design_from_msg(request.design)
        except DesignError as exc:
            response.success = False
            response.message = f"design rejected, the old one stays in use: {exc}"
            self.get_logger().warning(f"set_design: {response.message}")
            return response
        self.sim = self.sim.with_design(design)
        self.design_name = request.design.name
        self._chain_markers = ChainMarkers(design, self._header)
        self._clear_markers = True
        self._publish_design()
        response.success = True
        response.message = (f"design {design.digest()[:12]} in use (M={design.num_winches}, "
                            f"N={design.num_joints})")
        self.get_logger().info(f"set_design: {response.message}")
        return response

    def _publish_design(self) -> None:
        self._pub["design"].publish(design_to_msg(self.sim.design, self.design_name))
        self._tf.set_design(self.sim.design)

    def _tick(self) -> None:
        now = self.get_clock().now()
        dt = 0.0 if self._last_tick is None else (now - self._last_tick).nanoseconds * 1e-9
        self._last_tick = now
        sim = self.sim
        sim.advance(dt)
        shown = (sim, sim.solves, self.goal, self._clear_markers)
        if shown != self._shown:
            self._render(sim)
            self._shown = shown
        stamp = now.to_msg()
        self._header.stamp = self._joint_header.stamp = stamp
        self._ws.velocity = sim.winch_velocity.tolist()
        if self.angle_noise_std > 0:
            std, n, m = self.angle_noise_std, sim.design.num_joints, sim.design.num_winches
            self._js.position = (sim.equilibrium.joint_angles + self.rng.normal(0.0, std, n)).tolist()
            self._ws.position = (sim.winch_angles + self.rng.normal(0.0, std, m)).tolist()
        if self.position_noise_std > 0:
            tip = sim.points[-1] + self.rng.normal(0.0, self.position_noise_std, 2)
            self._ee.point.x, self._ee.point.y = float(tip[0]), float(tip[1])
        # Nothing non-finite leaves the node (a checked design keeps the model finite; this
        # is the last line, e.g. against noise that overflows).
        ws, p = self._ws, self._ee.point
        self._publish_state("winch_states", ws, ws.position, ws.velocity, ws.effort)
        self._publish_state("joint_states", self._js, self._js.position)
        self._publish_state("end_effector", self._ee, (p.x, p.y, p.z))
        self._pub["markers"].publish(self._markers)
        self._tf.publish(stamp)
        self._clear_markers = False

    def _publish_state(self, topic: str, msg, *values) -> None:
        if all_finite(*values):
            self._pub[topic].publish(msg)
        else:
            self._drops.drop(topic, "it holds a non-finite value (NaN or inf)")

    def _render(self, sim: SimTentacle) -> None:
        """Fill the state messages with the noise-free state of ``sim``."""
        n, m = sim.design.num_joints, sim.design.num_winches
        self._js.name = joint_names(n)
        self._js.position = np.asarray(sim.equilibrium.joint_angles).tolist()
        self._ws.name = winch_names(m)
        self._ws.position = sim.winch_angles.tolist()
        self._ws.effort = sim.winch_torque.tolist()
        self._ee.point.x, self._ee.point.y = (float(v) for v in sim.points[-1])
        self._markers = self._chain_markers.message(sim, self.goal, self._clear_markers)
        self._tf.update(sim.equilibrium.joint_angles)


def _msg_type(topic: str):
    return {"winch_states": JointState, "joint_states": JointState, "end_effector": PointStamped,
            "markers": MarkerArray, "design": TendonDesignMsg}[topic]


def main(args=None) -> int:
    return spin_node(SimNode, "sim_node", (ParameterError,), args)


if __name__ == "__main__":
    sys.exit(main())
