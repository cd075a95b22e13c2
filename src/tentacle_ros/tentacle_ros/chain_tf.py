"""The chain on TF and its robot model on ``robot_description``, for a node (imports rclpy).

Topics, as tf2_ros and robot_state_publisher use them (so RViz, Foxglove and tf2
listeners take them as they are):

* ``/tf`` (tf2_msgs/msg/TFMessage, global, not namespaced): reliable, volatile, depth 100
  (tf2_ros's dynamic broadcaster). The chain base -> link_1 -> ... -> link_N -> tip of
  :mod:`tentacle_model.frames`, one message holding all N + 1 transforms.
* ``/tf_static`` (the same type, global): reliable, transient local, depth 1 (tf2_ros's
  static broadcaster: a listener that starts later still gets it).
* ``robot_description`` (std_msgs/msg/String, in the node's namespace): reliable,
  transient local, depth 1 (latched); the URDF of :func:`tentacle_model.urdf.design_urdf`.

The numbers come from the pure :func:`tentacle_model.frames.chain_transforms`; this module
only fills messages.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from tentacle_interfaces import contract
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from tentacle_model.design import TendonDesign
from tentacle_model.frames import chain_frames, chain_transforms
from tentacle_model.urdf import design_urdf

TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
DESCRIPTION_TOPIC = "robot_description"


TF_QOS = contract.qos_profile(TF_TOPIC)  # the contract's, as tf2_ros's broadcasters use
TF_STATIC_QOS = contract.qos_profile(TF_STATIC_TOPIC)
DESCRIPTION_QOS = contract.qos_profile(DESCRIPTION_TOPIC)


def transform(parent: str, child: str, translation, quaternion, stamp: Time) -> TransformStamped:
    """One TransformStamped: the pose of ``child`` in ``parent``; translation (3,) m,
    quaternion (x, y, z, w)."""
    msg = TransformStamped(child_frame_id=child)
    msg.header.frame_id = parent
    msg.header.stamp = stamp
    t, q = msg.transform.translation, msg.transform.rotation
    t.x, t.y, t.z = (float(v) for v in translation)
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion)
    return msg


def static_publisher(node, transforms: list[TransformStamped]):
    """Publish ``transforms`` once on the latched ``/tf_static``; returns the publisher (keep
    it: a latched sample lives as long as its publisher)."""
    pub = node.create_publisher(TFMessage, TF_STATIC_TOPIC, TF_STATIC_QOS)
    pub.publish(TFMessage(transforms=transforms))
    return pub


class ChainTf:
    """The chain of one node on ``/tf`` and its design on ``robot_description``.

    Call :meth:`set_design` first and again on a design change (it republishes the URDF),
    :meth:`update` when the joint angles change, :meth:`publish` to send them stamped. The
    message is built once per design and moved in place, so a fast tick only restamps it.
    """

    def __init__(self, node):
        self._tf = node.create_publisher(TFMessage, TF_TOPIC, TF_QOS)
        self._description = node.create_publisher(String, DESCRIPTION_TOPIC, DESCRIPTION_QOS)
        self._stamp = Time()  # shared by every transform's header
        self._msg = TFMessage()
        self._lengths = np.zeros(0)

    def set_design(self, design: TendonDesign) -> None:
        self._lengths = np.asarray(design.link_lengths)
        parents, children = chain_frames(design.num_joints)
        self._msg = TFMessage(transforms=[transform(p, c, (0, 0, 0), (0, 0, 0, 1), self._stamp)
                                          for p, c in zip(parents, children)])
        self.update(np.zeros(design.num_joints))
        self._description.publish(String(data=design_urdf(design)))

    def update(self, joint_angles) -> None:
        """Move the frames to joint angles θ_J (N,) rad of the current design."""
        translations, quaternions = chain_transforms(joint_angles, self._lengths)
        for msg, t, q in zip(self._msg.transforms, translations.tolist(), quaternions.tolist()):
            tr, rot = msg.transform.translation, msg.transform.rotation
            tr.x, tr.y, tr.z = t
            rot.x, rot.y, rot.z, rot.w = q

    def publish(self, stamp: Time) -> None:
        self._stamp.sec, self._stamp.nanosec = stamp.sec, stamp.nanosec
        self._tf.publish(self._msg)
