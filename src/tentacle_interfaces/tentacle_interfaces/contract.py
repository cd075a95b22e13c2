"""The topic contract of the rig's ROS 2 graph: the one place that defines it.

Every node (sim, driver, vision, policy, recorder) takes its topic names, message
types and QoS from here, and the tests check the running graph against it. Names are
relative, so the namespace is applied the standard way (``--ros-args -r
__ns:=/tentacle``, the default used throughout the docs), except the conventional
globals ``/diagnostics``, ``/tf`` and ``/tf_static``.

Frames and units: SI, angles in rad. The ``base`` frame sits at joint 1; the chain
moves in its z = 0 plane with x along the straight chain, y to its left and z up
towards the overhead camera (REP 103). Joint names are ``joint_1``..``joint_N`` and
winch names ``winch_1``..``winch_M``.

QoS: every topic is RELIABLE (commands, states and episodes must not be silently
dropped, and the recorder must be able to keep everything), except the camera
streams, which use the sensor-data profile (BEST_EFFORT, depth 5): a late image is
worthless and must never stall the camera. ``design`` and ``goal`` are
TRANSIENT_LOCAL with depth 1 (latched), so a node that starts late still learns the
hardware and the current goal.

Those names are the model's (:mod:`tentacle_model.names`: ``joint_names``, ``winch_names``;
:mod:`tentacle_model.frames`: ``BASE_FRAME`` and the other frames), as are the rules of a
``winch_commands`` message (:mod:`tentacle_model.commands`): the pure model uses them with
no ROS installed.

The contract also owns the words of the ``episode`` topic (``EVENT_*``, ``OUTCOME_*`` and
their names, :data:`OUTCOME_NAMES`): every module imports them from here, and a test
(tentacle_bringup/test/test_vocabulary.py) fails on a copy of a topic type or an outcome
anywhere else.

Installed with the generated messages (``tentacle_interfaces.contract``, CMakeLists.txt),
so every package's ROS side imports it without depending on another package's nodes. It
imports nothing but the standard library: :func:`qos_profile` imports rclpy only when called.
"""
from __future__ import annotations

import dataclasses

NAMESPACE = "/tentacle"


@dataclasses.dataclass(frozen=True)
class QoS:
    """A QoS profile in plain terms (mapped to rclpy by :func:`qos_profile`)."""

    reliable: bool = True
    latched: bool = False  # TRANSIENT_LOCAL durability
    depth: int = 10


RELIABLE = QoS()
LATCHED = QoS(latched=True, depth=1)
SENSOR_DATA = QoS(reliable=False, depth=5)


@dataclasses.dataclass(frozen=True)
class Topic:
    name: str
    type: str  # ROS interface name, "pkg/msg/Type"
    qos: QoS
    publishers: str
    users: str
    meaning: str


TOPICS = {t.name: t for t in (
    Topic("winch_commands", "sensor_msgs/msg/JointState", RELIABLE, "policy node, teleop", "driver or sim",
          "goal winch angles θ_A: name winch_1..winch_M, position in rad"),
    Topic("winch_states", "sensor_msgs/msg/JointState", RELIABLE, "driver or sim", "policy, recorder",
          "measured winch angle (rad), velocity (rad/s), effort = winch torque (N m)"),
    Topic("joint_states", "sensor_msgs/msg/JointState", RELIABLE, "vision or sim", "policy, recorder",
          "joint angles θ_J: name joint_1..joint_N, position in rad"),
    Topic("end_effector", "geometry_msgs/msg/PointStamped", RELIABLE, "vision or sim", "policy, recorder",
          "tip of the last link in frame base, m (z = 0)"),
    Topic("goal", "geometry_msgs/msg/PointStamped", LATCHED, "policy node or a user", "sim markers, recorder",
          "reaching goal in frame base, m"),
    Topic("design", "tentacle_interfaces/msg/TendonDesign", LATCHED, "sim or driver", "policy, recorder",
          "the hardware parameters in use"),
    Topic("episode", "tentacle_interfaces/msg/Episode", QoS(depth=100), "policy node", "recorder, analysis",
          "start and end of each reaching episode"),
    Topic("markers", "visualization_msgs/msg/MarkerArray", RELIABLE, "sim, vision", "RViz, Foxglove",
          "chain, tendons and goal for display"),
    Topic("image_raw", "sensor_msgs/msg/Image", SENSOR_DATA, "vision (own camera), renderer", "vision",
          "overhead camera frames"),
    Topic("camera_info", "sensor_msgs/msg/CameraInfo", SENSOR_DATA, "vision (own camera), renderer", "vision",
          "intrinsics of image_raw"),
    Topic("image_annotated", "sensor_msgs/msg/Image", SENSOR_DATA, "vision (optional)", "operators",
          "camera frames with detected tags and the reason of any rejected frame"),
    Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", RELIABLE, "driver, vision, policy node",
          "operators", "servo, tracking and policy health"),
    Topic("true_joint_states", "sensor_msgs/msg/JointState", RELIABLE, "bus_emulator (emulated rig only)",
          "render_publisher, recorder, analysis",
          "the emulated chain's true joint angles θ_J, rad (never used by a product node)"),
    # TF as tf2_ros broadcasts it: global names, /tf depth 100, /tf_static latched
    Topic("/tf", "tf2_msgs/msg/TFMessage", QoS(depth=100), "sim, vision", "RViz, Foxglove",
          "base -> link_1 .. link_N -> tip, from the joint angles (tentacle_model.frames)"),
    Topic("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED, "vision", "RViz, Foxglove",
          "base -> camera_optical_frame from the camera calibration"),
    Topic("robot_description", "std_msgs/msg/String", LATCHED, "sim, vision", "RViz RobotModel, Foxglove",
          "URDF of the design in use (tentacle-model urdf)"),
    Topic("estop", "std_msgs/msg/Bool", LATCHED, "driver, an e-stop button or GUI", "driver, policy node",
          "true: e-stop engaged (torque off until the driver's ~/release, which publishes false)"),
)}

SERVICES = {
    "set_design": ("tentacle_interfaces/srv/SetDesign", "sim node",
                   "swap the design while running (the paper's online hardware update)"),
    "policy_node/start_episode": ("tentacle_interfaces/srv/StartEpisode", "policy node",
                                  "queue reaching episodes (goal, open or closed loop, repetitions)"),
    "policy_node/stop_episode": ("std_srvs/srv/Trigger", "policy node",
                                 "abort the running episode and drop the queued ones; the winches hold"),
    "driver_node/home": ("std_srvs/srv/Trigger", "driver",
                         "take the present winch angles as θ_A = 0 (tendons just taut) and save them"),
    "driver_node/reboot": ("std_srvs/srv/Trigger", "driver", "reboot every servo with a hardware error or silent"),
    "driver_node/estop": ("std_srvs/srv/Trigger", "driver", "torque off on every servo until ~/release"),
    "driver_node/release": ("std_srvs/srv/Trigger", "driver",
                            "clear the e-stop (publishes estop false): each servo holds where it is"),
}

# The vocabulary of an ``episode`` message (msg/Episode.msg), in plain Python so that the pure
# code (the policy runtime, the bag analysis) speaks it without the generated message class. A
# test checks each value against tentacle_interfaces.msg.Episode; nothing else may copy them.
EVENT_START, EVENT_END = 0, 1
OUTCOME_NONE, OUTCOME_REACHED, OUTCOME_TIMEOUT, OUTCOME_ABORTED = 0, 1, 2, 3
# value -> the name reports, logs and the policy runtime use ("none": an EVENT_START's outcome)
OUTCOME_NAMES = {OUTCOME_NONE: "none", OUTCOME_REACHED: "reached", OUTCOME_TIMEOUT: "timeout",
                 OUTCOME_ABORTED: "aborted"}
OUTCOME_VALUES = {name: value for value, name in OUTCOME_NAMES.items()}


def is_result(outcome: int, steps: int, horizon: int) -> bool:
    """Whether an episode END is a result: reached or timeout, with every step sent
    (``horizon`` < 0: not recorded, as in bags from before the field)."""
    return outcome in (OUTCOME_REACHED, OUTCOME_TIMEOUT) and (horizon < 0 or steps == horizon)

# What the recorder takes by default: the contract's topics but the camera streams.
# TF is left out too: every state it shows is in joint_states and the design (replay recomputes it).
RECORDED_BY_DEFAULT = tuple(n for n in TOPICS
                            if n not in ("image_raw", "camera_info", "image_annotated", "/diagnostics", "/tf",
                                         "/tf_static", "robot_description", "estop"))


def qos_profile(topic: str):
    """The rclpy QoSProfile of a contract topic (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    q = TOPICS[topic].qos
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=q.depth,
        reliability=ReliabilityPolicy.RELIABLE if q.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if q.latched else DurabilityPolicy.VOLATILE,
    )


def markdown_table() -> str:
    """The contract as the README's table (a test keeps the README in sync)."""
    rows = ["| topic | type | QoS | published by | used by | meaning |", "|---|---|---|---|---|---|"]
    for t in TOPICS.values():
        qos = ("reliable" if t.qos.reliable else "best effort") + (", latched" if t.qos.latched else "") \
            + f", depth {t.qos.depth}"
        rows.append(f"| `{t.name}` | {t.type} | {qos} | {t.publishers} | {t.users} | {t.meaning} |")
    return "\n".join(rows)
