"""The sim node publishing /tf and robot_description, received over DDS from its own process:
the frames are the model's (tentacle_model.frames, urdf), a design swap re-publishes both."""
import os
import signal
import threading
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from tentacle_interfaces import contract
from tentacle_model import solve
from tentacle_model.frames import chain_frames, chain_transforms
from tentacle_model.sampling import random_design
from tentacle_model.urdf import check_urdf, design_urdf

NS = "/tentacle"
EXACT = 1e-9
#: tf2_msgs/msg/TFMessage of ROS 2 Jazzy (ros2/geometry2), as the upstream build hashes it.
UPSTREAM_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


class Frames:
    """The test side: /tf, robot_description and joint_states of the node, as received."""

    def __init__(self, ros):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from tf2_msgs.msg import TFMessage

        from tentacle_ros.chain_tf import DESCRIPTION_QOS, TF_QOS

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
    # the translations and quaternions are chain_transforms, which tentacle_model's tests compose into FK
    return js


def test_sim_node_publishes_tf_and_robot_description(launch, ros, paper_design):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tentacle_interfaces.srv import SetDesign

    from tentacle_ros.chain_tf import DESCRIPTION_QOS
    from tentacle_ros.convert import design_to_msg, winch_command

    frames = Frames(ros)
    commands = ros.node.create_publisher(JointState, f"{NS}/winch_commands", contract.qos_profile("winch_commands"))
    sim = launch("tentacle_sim", "sim_node", "--ros-args", "-r", f"__ns:={NS}", "-p", "publish_rate:=100.0")
    ros.wait_for(lambda: sim.alive() and commands.get_subscription_count() > 0 and frames.last(frames.tf)
                 and frames.last(frames.description), 20, "the sim node's /tf and robot_description")

    # the wire type is upstream's tf2_msgs/msg/TFMessage, hash and all
    info = [i for i in ros.node.get_publishers_info_by_topic("/tf") if i.node_name == "sim_node"]
    assert [(i.topic_type, str(i.topic_type_hash)) for i in info] == \
        [("tf2_msgs/msg/TFMessage", UPSTREAM_TFMESSAGE_HASH)]

    urdf = frames.last(frames.description).data
    check_urdf(urdf, paper_design)
    straight = check_tf(frames, paper_design, np.zeros(3), "the straight chain")
    assert list(straight.name) == [j.get("name") for j in ET.fromstring(urdf).iter("joint")][:-1]  # URDF joints are the joint_states names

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

