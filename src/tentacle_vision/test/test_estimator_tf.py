"""joint_estimator's frames, in its own process: /tf of the estimated chain (against forward
kinematics of the angles it publishes), the calibrated camera on the latched /tf_static,
and the design's URDF on robot_description."""
import os
import signal
from pathlib import Path

import cv2
import numpy as np
import pytest

from tentacle_model import forward_kinematics
from tentacle_model.frames import chain_frames, chain_transforms, inverse_transform
from tentacle_model.urdf import check_urdf
from tentacle_vision.layout import TagCalibration

NS = ["--ros-args", "-r", "__ns:=/tentacle"]
REPO = Path(__file__).resolve().parents[3]
CALIBRATION = REPO / "config" / "vision" / "tag_calibration.yaml"
EXACT = 1e-9


def yaw(q) -> float:
    return 2 * np.arctan2(q.z, q.w)


def test_estimator_publishes_the_estimated_chain_and_the_camera(tmp_path, renderer, scene, design, launch, ros,
                                                                 inbox):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage


    angles = np.array([[0.0, 0.0, 0.0], [0.5, -0.4, 0.3], [-0.6, 0.2, 0.7]])
    for k, theta in enumerate(angles):
        cv2.imwrite(str(tmp_path / f"frame_{k}.png"), renderer.render(theta, seed=k))
    joints = inbox(JointState, "joint_states")
    tf = inbox(TFMessage, "/tf")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=images", "-p",
                  f"path:={tmp_path / 'frame_*.png'}", "-p", "wait_for_subscribers:=1", "-p", "frame_rate:=10.0")
    ros.wait_for(lambda: len(joints) >= len(angles) and len(tf) >= len(angles), 30,
                 "joint_states and /tf of every frame")

    with joints.lock, tf.lock:
        estimates, transforms = list(joints.items), list(tf.items)
    assert len(estimates) == len(transforms) == len(angles)
    for js, msg, theta in zip(estimates, transforms, angles):
        assert [t.header.stamp for t in msg.transforms] == [js.header.stamp] * 4  # stamped like the estimate
        assert ([t.header.frame_id for t in msg.transforms], [t.child_frame_id for t in msg.transforms]) == \
            chain_frames(3)
        want_t, want_q = chain_transforms(js.position, design.link_lengths)
        got_t = np.array([[t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]
                          for t in msg.transforms])
        got_q = np.array([[t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                           t.transform.rotation.w] for t in msg.transforms])
        assert np.allclose(got_t, want_t, atol=EXACT, rtol=0) and np.allclose(got_q, want_q, atol=EXACT, rtol=0)
        # chained by hand in the plane: the joints and the tip of forward kinematics
        heading, point, points = 0.0, np.zeros(2), []
        for t in msg.transforms:
            point = point + [np.cos(heading) * t.transform.translation.x, np.sin(heading) * t.transform.translation.x]
            heading += yaw(t.transform.rotation)
            points.append(point)
        assert np.allclose(points, forward_kinematics(np.array(js.position), design.link_lengths), atol=EXACT)
        assert np.abs(np.array(js.position) - theta).max() < 0.01  # and those are the rendered angles

    # late subscribers (after every frame): the latched camera pose and robot model
    static = inbox(TFMessage, "/tf_static")
    description = inbox(String, "robot_description")
    ros.wait_for(lambda: len(static) and len(description), 15, "the latched /tf_static and robot_description")
    (camera,) = [t for m in static.items for t in m.transforms]
    assert (camera.header.frame_id, camera.child_frame_id) == ("base", "camera_optical_frame")
    t, q = inverse_transform(TagCalibration.from_yaml(CALIBRATION).camera_from_plane)
    tr, rot = camera.transform.translation, camera.transform.rotation
    assert np.allclose([tr.x, tr.y, tr.z], t, atol=EXACT) and np.allclose([rot.x, rot.y, rot.z, rot.w], q, atol=EXACT)
    # the calibration found the rendered camera: above (0.17, 0) m, looking down (optical z = -z of base)
    centre = -scene.camera_from_base()[:3, :3].T @ scene.camera_from_base()[:3, 3]
    assert np.allclose(t, centre, atol=0.002), (t, centre)
    optical_z = 2 * np.array([q[0] * q[2] + q[1] * q[3], q[1] * q[2] - q[0] * q[3], 0.5 - q[0] ** 2 - q[1] ** 2])
    assert optical_z[2] < -0.999
    check_urdf(description.items[-1].data, design)

    pid = node.proc.pid
    assert node.stop(signal.SIGTERM) == 0, node.output()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
