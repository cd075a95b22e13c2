"""The ROS nodes end to end, in real processes: a rendered video through joint_estimator,
and render_publisher -> image_raw/camera_info -> joint_estimator (the emulated rig)."""
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import CameraInfo, Image, JointState
from visualization_msgs.msg import MarkerArray

from tentacle_interfaces import contract
from tentacle_model import end_effector
from tentacle_model.names import joint_names
from tentacle_sim.renderer import Occluder

NS = ["--ros-args", "-r", "__ns:=/tentacle"]


def test_video_file_end_to_end(tmp_path, renderer, scene, design, launch, ros, inbox):
    """A short MJPG video with known angles, two frames with link 3's tag covered: every
    other frame gives the right angles in order, the covered ones give none and are
    counted on /diagnostics; the node republishes the frames as image_raw."""
    t = np.linspace(0, 1, 12)
    angles = np.stack([0.6 * np.sin(2 * np.pi * t), -0.5 * np.sin(2 * np.pi * t + 1), 0.4 * np.cos(2 * np.pi * t)], -1)
    covered = {4, 9}
    writer = cv2.VideoWriter(str(tmp_path / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, scene.camera.size)
    for k, theta in enumerate(angles):
        occ = [Occluder(tuple(scene.tag_poses(theta)[3][:2]), (0.03, 0.03))] if k in covered else []
        writer.write(renderer.render(theta, seed=k, occluders=occ))
    writer.release()
    joints = inbox(JointState, "joint_states")
    tips = inbox(PointStamped, "end_effector")
    images = inbox(Image, "image_raw")
    infos = inbox(CameraInfo, "camera_info")
    markers = inbox(MarkerArray, "markers")
    diags = inbox(DiagnosticArray, "/diagnostics")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=video", "-p",
                  f"path:={tmp_path / 'clip.avi'}", "-p", "wait_for_subscribers:=1", "-p", "frame_rate:=20.0")
    ros.wait_for(lambda: len(joints) >= len(angles) - len(covered), 30, "joint_states of every uncovered frame")
    ros.wait_for(lambda: diags.estimator_values().get("frames") == str(len(angles)), 10, "diagnostics of all frames")
    d = diags.estimator_values()
    assert d["published"] == str(len(angles) - len(covered)) and d["rejected_missing_tag"] == str(len(covered))
    assert "tag 3 (link 3) not seen" in d["last_reason"] or d["last_reason"] == ""
    expected = angles[[k for k in range(len(angles)) if k not in covered]]
    got = np.array([m.position for m in joints.items])
    assert list(joints.items[0].name) == ["joint_1", "joint_2", "joint_3"]
    assert np.abs(got - expected).max() < 0.02, np.abs(got - expected).max()  # MJPG compression included
    tip_err = [np.linalg.norm([m.point.x - e[0], m.point.y - e[1]]) for m, e in
               zip(tips.items, end_effector(expected, design.link_lengths))]
    assert max(tip_err) < 0.005 and tips.items[0].header.frame_id == "base"
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in joints.items]
    assert np.all(np.diff(stamps) > 0)  # capture time of each frame
    ros.wait_for(lambda: len(images) >= 1 and len(infos) >= 1 and len(markers) >= 1, 5, "image_raw, camera_info, markers")
    assert images.items[0].width == 640 and images.items[0].encoding == "bgr8"
    assert infos.items[0].k[0] == 600.0
    assert node.alive()
    assert node.stop() == 0


def test_emulated_rig_render_publisher_to_estimator(launch, ros, design, inbox):
    """Truth JointStates -> render_publisher -> image_raw + camera_info -> joint_estimator
    (intrinsics from the camera_info topic) -> joint_states, matched to the truth by stamp."""
    truth_pub = ros.node.create_publisher(JointState, "/tentacle/truth/joint_states", contract.qos_profile("joint_states"))
    estimates = inbox(JointState, "joint_states")
    renderer = launch("tentacle_sim", "render_publisher", *NS, "-r", "joint_states:=truth/joint_states")
    estimator = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=topic", "-p", "camera_info_file:=''",
                       "-p", "allow_emulated_calibration:=true")
    ros.wait_for(lambda: truth_pub.get_subscription_count() >= 1, 15, "render_publisher subscribed to the truth")
    sent = {}
    rng = np.random.default_rng(8)

    def send():
        theta = rng.uniform(-0.8, 0.8, 3)
        msg = JointState(name=joint_names(3), position=[float(v) for v in theta])
        msg.header.stamp = ros.node.get_clock().now().to_msg()
        sent[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = theta
        truth_pub.publish(msg)

    # camera streams are best effort: keep sending until estimates arrive and enough match
    def matched():
        if len(sent) < 200:
            send()
        with estimates.lock:
            return sum((m.header.stamp.sec, m.header.stamp.nanosec) in sent for m in estimates.items) >= 5

    ros.wait_for(matched, 40, "5 estimates matched to truth by stamp", interval=0.1)
    with estimates.lock:
        pairs = [(np.array(m.position), sent[(m.header.stamp.sec, m.header.stamp.nanosec)])
                 for m in estimates.items if (m.header.stamp.sec, m.header.stamp.nanosec) in sent]
    errors = np.abs(np.array([p - q for p, q in pairs]))
    assert errors.max() < 0.01, errors.max()
    assert renderer.alive() and estimator.alive()
    assert estimator.stop() == 0 and renderer.stop() == 0


def test_bad_parameter_is_a_clear_error(launch, ros):
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=webcam")
    node.proc.wait(20)
    assert node.proc.returncode == 1
    assert "parameter source: must be topic, device, video or images" in node.output()


# --- limits: broken files, huge frames, non-finite estimates ------------------------------------
REPO = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("param", ["camera_info_file", "tags_file", "calibration_file", "design_file"])
def test_a_broken_file_stops_the_estimator_with_one_line(launch, tmp_path, param):
    path = tmp_path / "broken.yaml"
    path.write_text("a: [1, 2\nb: 3\n")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", f"{param}:={path}")
    assert node.proc.wait(30) == 1
    out = node.output()
    assert "Traceback" not in out, out
    lines = [line for line in out.splitlines() if str(path) in line]
    assert len(lines) == 1 and lines[0].startswith("joint_estimator: ") and "not valid YAML" in lines[0], out


def test_oversized_frames_are_refused_and_counted(launch, ros, renderer, inbox):
    """An image_raw beyond 4096 px a side is refused from its header (before its data are
    converted) and counted on /diagnostics; the node lives on and estimates the next good frame."""
    from tentacle_vision.images import MAX_FRAME_SIDE, array_to_image

    pub = ros.node.create_publisher(Image, "/tentacle/image_raw", contract.qos_profile("image_raw"))
    joints = inbox(JointState, "joint_states")
    diags = inbox(DiagnosticArray, "/diagnostics")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=topic", "-p",
                  "allow_emulated_calibration:=true")
    ros.wait_for(lambda: pub.get_subscription_count() >= 1, 20, "the estimator subscribed to image_raw")
    side = MAX_FRAME_SIDE + 4
    header_only = Image(width=8000, height=8000, encoding="mono8", step=8000, data=b"\0" * 64)
    # a whole frame, its data matching its header, beyond the limit in width: 4 rows keep it at
    # 16 kB, since a 16.8 MB best-effort sample across processes was at times never delivered
    # in 30 s on a loaded CI machine (the transport's right, and not what this test is about)
    real = Image(width=side, height=4, encoding="mono8", step=side, data=bytes(side * 4))
    for k, (frame, shown) in enumerate(((header_only, "8000x8000 px"), (real, f"{side}x4 px"))):
        def counted():  # camera streams are best effort: send until the node has seen one
            d = diags.estimator_values()
            if int(d.get("rejected_oversize", 0)) > k and shown in d.get("last_reason", ""):
                return d
            pub.publish(frame)
            return None
        d = ros.wait_for(counted, 30, f"the {shown} frame counted on /diagnostics", interval=0.3)
        assert node.alive(), node.output()
    assert d["published"] == "0" and "frame too large" in d["last_reason"] and f"at most {MAX_FRAME_SIDE}x" in d["last_reason"]
    assert int(d["unusable_frames"]) >= int(d["rejected_oversize"]) >= 2
    assert len(joints) == 0

    theta = np.array([0.3, -0.2, 0.4])
    good = array_to_image(renderer.render(theta, seed=1), ros.node.get_clock().now().to_msg(), "camera")

    def estimated():
        if len(joints):
            return True
        pub.publish(good)
        return False
    ros.wait_for(estimated, 30, "an estimate of a normal frame after the refused ones", interval=0.2)
    assert np.abs(np.array(joints.items[0].position) - theta).max() < 0.01
    assert node.alive() and "Traceback" not in node.output()
    assert node.stop() == 0


def test_non_finite_estimates_are_never_published(monkeypatch, renderer):
    """The node's last line: an estimate holding NaN/inf is dropped with an error naming the
    topics and counted implausible (in-process node, publishers replaced by recorders)."""
    import rclpy
    from rclpy.time import Time

    from tentacle_vision.estimator import Estimate
    from tentacle_vision.estimator_node import JointEstimatorNode

    monkeypatch.chdir(REPO)  # the default file parameters are relative
    rclpy.init(args=["--ros-args", "-p", "allow_emulated_calibration:=true"])  # the shipped, emulated files
    try:
        node = JointEstimatorNode()
        sent = []
        for pub in (node.joint_pub, node.ee_pub, node.marker_pub):
            monkeypatch.setattr(pub, "publish", sent.append)
        frame = renderer.render([0.3, -0.2, 0.4], seed=1)
        for bad in (Estimate(ok=True, joint_angles=np.array([0.1, np.nan, 0.0]), end_effector=np.array([0.2, 0.0])),
                    Estimate(ok=True, joint_angles=np.zeros(3), end_effector=np.array([np.inf, 0.0]))):
            monkeypatch.setattr(node.estimator, "estimate", lambda image, bad=bad: bad)
            node.process(frame, Time())
        assert sent == []
        assert (node.tally.frames, node.tally.published, node.tally.rejected["implausible"]) == (2, 0, 2)
        assert node.tally.last_reason == "estimate not finite, not published"
        assert node._drops.dropped == {"joint_states and end_effector": 2}
        monkeypatch.undo()
        node.process(frame, Time())  # the real estimator and publishers: published
        assert node.tally.published == 1
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def estimator_status(inbox):
    """The latest joint_estimator DiagnosticStatus on /diagnostics, or None."""
    with inbox.lock:
        for msg in reversed(inbox.items):
            for status in msg.status:
                if status.name == "tentacle_vision: joint_estimator":
                    return status
    return None


def test_unreadable_image_files_are_counted_and_warned_about(tmp_path, renderer, launch, ros, visible_configurations,
                                                            inbox):
    """source: images with a corrupt file among good ones: the file is skipped, but counted
    and named on /diagnostics as a WARN (not an OK with the file silently gone)."""
    from diagnostic_msgs.msg import DiagnosticStatus

    theta = visible_configurations(renderer, 1, seed=5)[0]
    cv2.imwrite(str(tmp_path / "frame_000.png"), renderer.render(theta, seed=0))
    (tmp_path / "frame_001.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated, not an image")
    diags = inbox(DiagnosticArray, "/diagnostics")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=images",
                  "-p", f"path:={tmp_path / 'frame_*.png'}")

    def counted():
        assert node.alive(), node.output()
        return diags.estimator_values().get("unreadable_files") == "1" and \
            diags.estimator_values().get("frames") == "1"
    ros.wait_for(counted, 30, "/diagnostics counting the unreadable file")
    status = estimator_status(diags)
    values = {kv.key: kv.value for kv in status.values}
    assert values["published"] == "1"  # the good frame went through
    assert values["last_unreadable_file"] == str(tmp_path / "frame_001.png")
    assert status.level == DiagnosticStatus.WARN, status
    assert "1 unreadable" in status.message and "frame_001.png" in status.message, status.message
    assert "frame_001.png: not a readable image" in node.output()
    assert node.stop() == 0


def test_a_second_joint_states_publisher_is_a_diagnostics_warning(launch, ros, inbox):
    """Another node publishing joint_states in the estimator's namespace: a log warning naming
    it and a WARN on /diagnostics within about 2 s; back to OK once it is gone."""
    from diagnostic_msgs.msg import DiagnosticStatus

    diags = inbox(DiagnosticArray, "/diagnostics")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=topic", "-p",
                  "allow_emulated_calibration:=true")
    ros.wait_for(lambda: estimator_status(diags) is not None, 30, "the estimator's diagnostics")
    assert estimator_status(diags).level == DiagnosticStatus.OK
    other = ros.node.create_publisher(JointState, "/tentacle/joint_states", contract.qos_profile("joint_states"))
    me = ros.node.get_fully_qualified_name()
    start = time.monotonic()

    def shared():
        s = estimator_status(diags)
        return s is not None and s.level == DiagnosticStatus.WARN and \
            {kv.key: kv.value for kv in s.values}.get("other_publishers") == f"joint_states: {me}"
    ros.wait_for(shared, 15, "a WARN naming the second joint_states publisher")
    took = time.monotonic() - start
    print(f"WARN {took:.2f} s after the second publisher was created")
    assert took < 2.0 + 1.0 + 2.0, took  # 2 s + the 1 Hz diagnostics period + a shared machine's margin
    assert f"/tentacle/joint_states: also published by {me}" in node.output()
    assert me in estimator_status(diags).message
    ros.node.destroy_publisher(other)
    ros.wait_for(lambda: estimator_status(diags).level == DiagnosticStatus.OK, 15, "OK again once it is gone")
    assert "/tentacle/joint_states: this node is its only publisher again" in node.output()
    assert node.stop() == 0
