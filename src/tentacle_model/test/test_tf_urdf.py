"""The chain's frames (pure, against forward kinematics), its URDF (parsed and checked
against the design, and a tampered one refused), ``tentacle-model urdf``, and the sim node
publishing /tf and robot_description, received over DDS from its own process."""
import os
import signal
import subprocess
import sys
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from tentacle_interfaces import contract
from tentacle_model import forward_kinematics, solve
from tentacle_model.frames import BASE_FRAME, TIP_FRAME, chain_frames, chain_transforms, inverse_transform
from tentacle_model.names import joint_names
from tentacle_model.sampling import random_design
from tentacle_model.urdf import UrdfError, check_urdf, design_urdf, joint_effort

REPO = Path(__file__).resolve().parents[3]
DESIGN = REPO / "config" / "designs" / "paper_initial.yaml"
NS = "/tentacle"
EXACT = 1e-9
#: tf2_msgs/msg/TFMessage of ROS 2 Jazzy (ros2/geometry2), as the upstream build hashes it.
UPSTREAM_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def matrix(translation, quaternion) -> np.ndarray:
    """(..., 4, 4) homogeneous transforms from translations (..., 3) and unit quaternions
    (..., 4) as (x, y, z, w): the general formula, nothing planar assumed."""
    x, y, z, w = np.moveaxis(np.asarray(quaternion), -1, 0)
    r = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)
    out = np.zeros((*r.shape[:-2], 4, 4))
    out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = r, translation, 1.0
    return out


def poses_in_base(translations, quaternions) -> np.ndarray:
    """(..., N + 1, 4, 4) pose of each child frame in base, by chaining parent -> child."""
    steps = matrix(translations, quaternions)
    out = steps.copy()
    for k in range(1, steps.shape[-3]):
        out[..., k, :, :] = out[..., k - 1, :, :] @ steps[..., k, :, :]
    return out


# --- frames (pure) --------------------------------------------------------------------------
def test_the_tree_is_one_chain_from_base_to_tip():
    parents, children = chain_frames(3)
    assert parents == ["base", "link_1", "link_2", "link_3"]
    assert children == ["link_1", "link_2", "link_3", "tip"]
    assert BASE_FRAME == "base" and TIP_FRAME == "tip"


def test_composed_transforms_are_forward_kinematics_in_any_batch_shape():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-2, 2, (5, 2, 4))
    lengths = rng.uniform(0.05, 0.2, (2, 4))  # broadcast over the first axis
    translations, quaternions = chain_transforms(theta, lengths)
    assert translations.shape == (5, 2, 5, 3) and quaternions.shape == (5, 2, 5, 4)
    assert np.allclose(np.linalg.norm(quaternions, axis=-1), 1.0)
    poses = poses_in_base(translations, quaternions)
    points = forward_kinematics(theta, lengths)  # (5, 2, 5, 2): joints 1..N, then the tip
    assert np.allclose(poses[..., :2, 3], points, atol=EXACT, rtol=0)
    assert np.allclose(poses[..., 2, 3], 0.0) and np.allclose(poses[..., 2, 2], 1.0)  # in the plane, z up
    # x of link_j points along link j, to joint j + 1 (the tip for j = N)
    along = np.diff(points, axis=-2) / lengths[..., None]
    assert np.allclose(poses[..., :-1, :2, 0], along, atol=EXACT, rtol=0)
    assert np.allclose(poses[..., -1, :3, :3], poses[..., -2, :3, :3])  # the tip turns with link N


def test_mismatched_lengths_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="link_lengths: last axis must match joint_angles"):
        chain_transforms(np.zeros(3), np.ones(2))


def test_inverse_transform_gives_the_camera_in_base():
    from scipy.spatial.transform import Rotation

    base_in_camera = np.eye(4)
    base_in_camera[:3, :3] = Rotation.from_euler("xyz", [3.1, 0.02, -1.6]).as_matrix()
    base_in_camera[:3, 3] = [0.01, -0.17, 0.6]
    t, q = inverse_transform(base_in_camera)
    assert q[3] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(matrix(t, q) @ base_in_camera, np.eye(4), atol=1e-12)
    with pytest.raises(ValueError, match="matrix: must be a 4x4"):
        inverse_transform(np.eye(3))


# --- URDF -----------------------------------------------------------------------------------
def joint_chain(urdf: str) -> dict:
    """{joint name: (type, parent, child, origin xyz, axis xyz, (lower, upper))} as parsed."""
    out = {}
    for joint in ET.fromstring(urdf).findall("joint"):
        axis, limit = joint.find("axis"), joint.find("limit")
        out[joint.get("name")] = (
            joint.get("type"), joint.find("parent").get("link"), joint.find("child").get("link"),
            [float(v) for v in joint.find("origin").get("xyz").split()],
            None if axis is None else [float(v) for v in axis.get("xyz").split()],
            None if limit is None else (float(limit.get("lower")), float(limit.get("upper"))))
    return out


@pytest.mark.parametrize("which", ["paper", "random"])
def test_urdf_joint_chain_is_the_design(paper_design, which):
    design = paper_design if which == "paper" else random_design(np.random.default_rng(4), 2, 5)
    n, lengths = design.num_joints, design.link_lengths
    urdf = design_urdf(design)
    robot = ET.fromstring(urdf)
    assert robot.tag == "robot"
    assert [link.get("name") for link in robot.findall("link")] == \
        ["base"] + [f"link_{j + 1}" for j in range(n)] + ["tip"]
    chain = joint_chain(urdf)
    assert list(chain) == joint_names(n) + ["tip_joint"]  # the names joint_states carries
    for j, name in enumerate(joint_names(n)):
        kind, parent, child, origin, axis, limits = chain[name]
        assert (kind, parent, child) == ("revolute", "base" if j == 0 else f"link_{j}", f"link_{j + 1}")
        assert origin == [float(lengths[j - 1]) if j else 0.0, 0.0, 0.0]
        assert axis == [0.0, 0.0, 1.0]
        assert limits == tuple(design.joint_limits[j].tolist())
    assert chain["tip_joint"] == ("fixed", f"link_{n}", "tip", [float(lengths[-1]), 0.0, 0.0], None, None)
    efforts = [float(e.get("effort")) for e in robot.iter("limit")]
    assert np.allclose(efforts, joint_effort(design)) and all(e > 0 for e in efforts)
    check_urdf(urdf, design)


def test_paper_design_joint_effort_is_the_elastic_torque_at_the_stops(paper_design):
    # k R^e |R^e θ + l_pre| at θ = ±π/2, l_pre = 0: 300 · 0.015 · 0.015 · π/2 N m
    assert np.allclose(joint_effort(paper_design), 300 * 0.015 * 0.015 * np.pi / 2)


def tampered(urdf: str, joint: str, tag: str, attribute: str, value: str) -> str:
    robot = ET.fromstring(urdf)
    element = robot.find(f"joint[@name='{joint}']")
    element = element if tag == "" else element.find(tag)
    element.set(attribute, value)
    return ET.tostring(robot, encoding="unicode")


@pytest.mark.parametrize("joint, tag, attribute, value, message", [
    ("joint_2", "limit", "upper", "1.5", r"joint joint_2: limit upper \(rad\): must be \[1.5707"),
    ("joint_1", "limit", "lower", "-1.0", r"joint joint_1: limit lower"),
    ("joint_3", "origin", "xyz", "0.13 0 0", r"joint joint_3: origin xyz \(m\): must be \[0.12, 0.0, 0.0\]"),
    ("joint_2", "origin", "rpy", "0 0 0.1", r"joint joint_2: origin rpy"),
    ("joint_2", "axis", "xyz", "0 0 -1", r"joint joint_2: axis"),
    ("joint_3", "parent", "link", "link_1", r"joint joint_3: parent link must be 'link_2', got 'link_1'"),
    ("tip_joint", "origin", "xyz", "0.1 0 0", r"joint tip_joint: origin xyz"),
    ("joint_1", "", "type", "continuous", r"joint joint_1: type must be revolute"),
    ("joint_2", "", "name", "elbow", r"joints: must be \['joint_1', 'joint_2', 'joint_3', 'tip_joint'\]"),
    ("joint_1", "limit", "upper", "wide", r"joint joint_1 limit: upper must be 1 number"),
])
def test_a_urdf_that_disagrees_with_the_design_fails_the_check(paper_design, joint, tag, attribute, value,
                                                               message):
    bad = tampered(design_urdf(paper_design), joint, tag, attribute, value)
    with pytest.raises(UrdfError, match=message):
        check_urdf(bad, paper_design)


def test_the_urdf_of_another_design_fails_the_check(paper_design):
    longer = paper_design.with_changes(link_lengths=[0.12, 0.15, 0.12])
    with pytest.raises(UrdfError, match=r"joint joint_3: origin xyz \(m\): must be \[0.15"):
        check_urdf(design_urdf(paper_design), longer)
    with pytest.raises(UrdfError, match="links: must be"):
        check_urdf(design_urdf(paper_design), random_design(np.random.default_rng(1), 2, 4))
    with pytest.raises(UrdfError, match="urdf: not well-formed XML"):
        check_urdf("<robot>", paper_design)


def cli(*args):
    exe = Path(sys.prefix) / "bin" / "tentacle-model"  # the installed console script
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=60, cwd=REPO)


def test_cli_writes_the_urdf_to_a_file_or_stdout(tmp_path, paper_design):
    out = tmp_path / "models" / "paper.urdf"
    done = cli("urdf", DESIGN, "--out", out)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(out) and out.read_text() == design_urdf(paper_design)
    done = cli("urdf", DESIGN)
    assert done.returncode == 0 and done.stdout == design_urdf(paper_design)


def test_cli_refuses_a_bad_design_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(DESIGN.read_text().replace("link_lengths: [0.12, 0.12, 0.12]", "link_lengths: [0.12, -0.1, 0.12]"))
    done = cli("urdf", bad, "--out", tmp_path / "x.urdf")
    assert done.returncode == 2 and not (tmp_path / "x.urdf").exists()
    assert done.stderr.count("\n") == 1 and "link_lengths: every value must be > 0" in done.stderr


# --- the sim node in its own process ---------------------------------------------------------
class Frames:
    """The test side: /tf, robot_description and joint_states of the node, as received."""

    def __init__(self, ros):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from tf2_msgs.msg import TFMessage

        from tentacle_model.ros.chain_tf import DESCRIPTION_QOS, TF_QOS

        self.ros, self.lock = ros, threading.Lock()
        self.tf, self.description, self.joints = [], [], []
        node = ros.node
        node.create_subscription(TFMessage, "/tf", self._keep(self.tf), TF_QOS)
        node.create_subscription(String, f"{NS}/robot_description", self._keep(self.description),
                                 DESCRIPTION_QOS)
        node.create_subscription(JointState, f"{NS}/joint_states", self._keep(self.joints),
                                 contract.qos_profile("joint_states"))

    def _keep(self, into):
        def keep(msg):
            with self.lock:
                into.append(msg)
        return keep

    def last(self, messages):
        with self.lock:
            return messages[-1] if messages else None

    def tf_after(self, joints_stamp):
        """The first /tf message stamped at or after ``joints_stamp`` (a builtin Time)."""
        def find():
            with self.lock:
                for msg in self.tf:
                    s = msg.transforms[0].header.stamp
                    if (s.sec, s.nanosec) >= (joints_stamp.sec, joints_stamp.nanosec):
                        return msg
            return None
        return self.ros.wait_for(find, 10, "a /tf message after the joint_states")


def tf_arrays(msg):
    parents = [t.header.frame_id for t in msg.transforms]
    children = [t.child_frame_id for t in msg.transforms]
    translations = np.array([[t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]
                             for t in msg.transforms])
    quaternions = np.array([[t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                             t.transform.rotation.w] for t in msg.transforms])
    return parents, children, translations, quaternions


def check_tf(frames, design, expected_angles, what):
    """Wait for joint_states at ``expected_angles``; the /tf after it must be that chain."""
    def settled():
        js = frames.last(frames.joints)
        return js if js is not None and len(js.position) == design.num_joints and np.allclose(
            js.position, expected_angles, atol=EXACT, rtol=0) else None
    js = frames.ros.wait_for(settled, 15, what)
    parents, children, translations, quaternions = tf_arrays(frames.tf_after(js.header.stamp))
    assert (parents, children) == chain_frames(design.num_joints)
    want_t, want_q = chain_transforms(expected_angles, design.link_lengths)
    assert np.allclose(translations, want_t, atol=EXACT, rtol=0)
    assert np.allclose(quaternions, want_q, atol=EXACT, rtol=0)
    points = forward_kinematics(expected_angles, design.link_lengths)
    assert np.allclose(poses_in_base(translations, quaternions)[:, :2, 3], points, atol=EXACT, rtol=0)
    return js


def test_sim_node_publishes_tf_and_robot_description(launch, ros, paper_design):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tentacle_interfaces.srv import SetDesign

    from tentacle_model.ros.chain_tf import DESCRIPTION_QOS
    from tentacle_model.ros.convert import design_to_msg, winch_command

    frames = Frames(ros)
    commands = ros.node.create_publisher(JointState, f"{NS}/winch_commands", contract.qos_profile("winch_commands"))
    sim = launch("tentacle_model", "sim_node", "--ros-args", "-r", f"__ns:={NS}", "-p", "publish_rate:=100.0")
    ros.wait_for(lambda: sim.alive() and commands.get_subscription_count() > 0 and frames.last(frames.tf)
                 and frames.last(frames.description), 20, "the sim node's /tf and robot_description")

    # the wire type is upstream's tf2_msgs/msg/TFMessage, hash and all
    info = [i for i in ros.node.get_publishers_info_by_topic("/tf") if i.node_name == "sim_node"]
    assert [(i.topic_type, str(i.topic_type_hash)) for i in info] == \
        [("tf2_msgs/msg/TFMessage", UPSTREAM_TFMESSAGE_HASH)]

    urdf = frames.last(frames.description).data
    check_urdf(urdf, paper_design)
    straight = check_tf(frames, paper_design, np.zeros(3), "the straight chain")
    assert list(straight.name) == list(joint_chain(urdf))[:-1]  # URDF joints are the joint_states names

    cmd = np.array([1.0, 2.0])
    commands.publish(winch_command(cmd))
    check_tf(frames, paper_design, solve(paper_design, cmd).joint_angles, "joint_states for [1, 2]")

    # a design swap: a new robot_description, and /tf with the new design's frames
    other = random_design(np.random.default_rng(5), 2, 4)
    client = ros.node.create_client(SetDesign, f"{NS}/set_design")
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(SetDesign.Request(design=design_to_msg(other, "other")))
    ros.wait_for(future.done, 10, "the set_design response")
    assert future.result().success, future.result().message
    ros.wait_for(lambda: frames.last(frames.description).data == design_urdf(other), 10,
                 "robot_description of the new design")
    check_tf(frames, other, solve(other, cmd).joint_angles, "joint_states of the new design")

    # a listener that joins late still gets the latched description
    late = []
    ros.node.create_subscription(String, f"{NS}/robot_description", late.append, DESCRIPTION_QOS)
    ros.wait_for(lambda: late, 10, "the latched robot_description for a late subscriber")
    assert late[-1].data == design_urdf(other)

    pid = sim.proc.pid
    assert sim.stop(signal.SIGTERM) == 0, sim.output()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


# --- the shipped viewer configurations ---------------------------------------------------------
def display_topics(rviz: dict) -> dict:
    """{display class: (topic, reliability, durability)} of an RViz config."""
    out = {}
    for d in rviz["Visualization Manager"]["Displays"]:
        topic = d.get("Topic") or d.get("Description Topic")
        if topic:
            out[d["Class"]] = (topic["Value"], topic["Reliability Policy"], topic["Durability Policy"])
    return out


def test_rviz_config_subscribes_as_the_nodes_publish():
    import yaml

    from tentacle_model.ros.chain_tf import DESCRIPTION_QOS, DESCRIPTION_TOPIC

    rviz = yaml.safe_load((REPO / "config" / "viewers" / "tentacle.rviz").read_text())
    assert rviz["Visualization Manager"]["Global Options"]["Fixed Frame"] == BASE_FRAME
    classes = {d["Class"] for d in rviz["Visualization Manager"]["Displays"]}
    assert {"rviz_default_plugins/RobotModel", "rviz_default_plugins/TF"} <= classes
    topics = display_topics(rviz)
    assert topics["rviz_default_plugins/RobotModel"] == (f"{NS}/{DESCRIPTION_TOPIC}", "Reliable", "Transient Local")
    assert DESCRIPTION_QOS.durability.name == "TRANSIENT_LOCAL"
    for cls, name in (("rviz_default_plugins/MarkerArray", "markers"), ("rviz_default_plugins/PointStamped", "goal"),
                      ("rviz_default_plugins/Image", "image_raw")):
        topic, reliability, durability = topics[cls]
        qos = contract.TOPICS[name].qos
        assert topic == f"{NS}/{name}"
        # a reliable subscriber never matches a best-effort publisher; latched topics need a latched one
        assert reliability == ("Reliable" if qos.reliable else "Best Effort"), cls
        assert durability == ("Transient Local" if qos.latched else "Volatile"), cls


def test_foxglove_layout_shows_tf_markers_image_and_joint_angles(paper_design):
    import json

    layout = json.loads((REPO / "config" / "viewers" / "tentacle_layout.json").read_text())
    panels = layout["configById"]
    three_d, image, plot = panels["3D!tentacle"], panels["Image!camera"], panels["Plot!joints"]
    assert three_d["followTf"] == BASE_FRAME and f"{NS}/markers" in three_d["topics"]
    (urdf,) = [lay for lay in three_d["layers"].values() if lay["layerId"] == "foxglove.Urdf"]
    assert (urdf["sourceType"], urdf["topic"]) == ("topic", f"{NS}/robot_description")
    assert image["imageMode"]["imageTopic"] == f"{NS}/image_raw"
    assert [p["value"] for p in plot["paths"]] == \
        [f"{NS}/joint_states.position[{j}]" for j in range(paper_design.num_joints)]
    assert [p["label"] for p in plot["paths"]] == joint_names(paper_design.num_joints)
    used = json.dumps(layout["layout"])
    assert all(panel in used for panel in panels)  # every configured panel is on screen
