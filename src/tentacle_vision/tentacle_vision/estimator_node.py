"""joint_estimator: the overhead camera as the chain's joint encoder.

Frames come from ``source``: ``topic`` (subscribe to image_raw, intrinsics from
``camera_info_file`` or, when that is empty, the camera_info topic), ``device`` (V4L2
camera ``device``), ``video`` (file ``path``) or ``images`` (glob ``path``). With its own
source the node also publishes each frame as image_raw with camera_info.

Per frame: joint_states (θ_J, rad) and end_effector (m, frame base), stamped with the
frame's capture time, and markers. A frame with a missing tag or an implausible pose
publishes none of them, is counted on /diagnostics (1 Hz) and logged (throttled). ``debug_image`` adds
``image_annotated`` (detected corners, tag ids, and the failure reason). A frame larger
than :data:`tentacle_vision.images.MAX_FRAME_SIDE` px a side or
:data:`~tentacle_vision.images.MAX_FRAME_BYTES` is refused from its header, before its
data are converted, and counted (``rejected_oversize``). An estimate holding NaN or inf is
never published (an error naming the topic, at most once a second; counted implausible).

An image file of ``source: images`` that does not decode is skipped and counted on
/diagnostics (``unreadable_files``, ``last_unreadable_file``; WARN). Another node publishing
joint_states or end_effector in this namespace is a log warning naming it and a WARN
(``other_publishers``) until it is gone.

Frames: each published estimate also goes to ``/tf`` (base -> link_1 .. link_N -> tip at the
estimated angles, stamped like joint_states), the design's URDF is latched on
``robot_description`` and the calibrated camera pose on ``/tf_static`` (base ->
``camera_optical_frame``, from ``calibration_file``); see :mod:`tentacle_ros.chain_tf`.

Parameters (defaults): source (topic), device ('0': a V4L2 path such as /dev/v4l/by-id/...,
or an index; which device it is, is logged, and an index is a warning where by-id names exist),
width, height (0 px), pixel_format (''), fps (0 Hz): what a device is asked for (0 / '' = its
own choice; what it refuses is a warning, a frame size other than camera_info's an error),
path (''), frame_rate (30.0 Hz, playback pace of files; 0 = as fast as processed),
wait_for_subscribers (0: before the first frame of its own source, wait until joint_states has
this many subscribers), allow_emulated_calibration (false: an emulated calibration file,
``meta.source: emulated``, is refused for source device or topic; see
:mod:`tentacle_vision.provenance`),
camera_info_file (config/vision/camera_info.yaml), tags_file (config/vision/tags.yaml),
calibration_file (config/vision/tag_calibration.yaml), design_file
(config/designs/paper_initial.yaml), frame_id (camera), debug_image (false). The file
parameters follow :func:`tentacle_model.paths.resolve_input`: a relative path is taken from
the working directory, then from the share directory that ships it (tentacle_vision,
tentacle_model for the design), so the defaults work from any directory; camera_info_file and
calibration_file may start with ``$TENTAMORPH_HOME/`` (the rig graph's do), and a missing one
names the ``tentacle-vision-calibrate`` command that makes it.

Every rejected frame is counted per kind on /diagnostics (:mod:`tentacle_vision.tally`:
rejected_missing_tag, rejected_implausible, rejected_oversize, rejected_size_mismatch,
rejected_bad_image, rejected_no_camera_info) and logged, each kind at most once per 5 s with
its reason and count.
"""
from __future__ import annotations

import dataclasses
import sys
import threading
import time

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import CameraInfo, Image, JointState
from visualization_msgs.msg import Marker, MarkerArray

from tentacle_interfaces import contract
from tentacle_model import forward_kinematics
from tentacle_model.frames import BASE_FRAME, CAMERA_OPTICAL_FRAME, inverse_transform
from tentacle_model.names import joint_names
from tentacle_ros.node_main import DropLog, all_finite, spin_node
from tentacle_ros.params import ParameterError, declare
from tentacle_model.paths import (DEFAULT_CAMERA_INFO, DEFAULT_DESIGN, DEFAULT_TAG_CALIBRATION, DEFAULT_TAGS, DESIGNS,
                                  VISION, InputNotFoundError, expand_state_home, resolve_inputs)
from tentacle_ros.chain_tf import ChainTf, static_publisher, transform
from tentacle_ros.topic_owner import TopicOwner

from .camera import CameraModel
from .estimator import IMPLAUSIBLE, Estimate, estimator_from_files
from .images import array_to_image, camera_from_msg, camera_info_msg, frame_size_problem, image_to_array
from .layout import TagCalibration
from .provenance import MAKES, check_provenance
from .sources import CameraSettings, SourceError, describe_device, device_target, open_source
from .tally import Tally
from .yamlio import read_design

DEBUG_TOPIC = "image_annotated"


# file parameters -> what ships them (tentacle_model.paths)
FILE_PARAMS = {"camera_info_file": VISION, "tags_file": VISION, "calibration_file": VISION, "design_file": DESIGNS}


class JointEstimatorNode(Node):
    def __init__(self):
        super().__init__("joint_estimator")
        p = {name: declare(self, name, default, description, **rule) for name, default, description, rule in (
            ("source", "topic", "where frames come from: topic | device | video | images", {}),
            ("path", "", "video file (source video) or image glob (source images)", {}),
            ("frame_rate", 30.0, "playback pace of files (0 = as fast as processed)", {"unit": "Hz", "minimum": 0.0}),
            ("wait_for_subscribers", 0, "before the first frame of its own source, wait for this many "
             "joint_states subscribers", {"minimum": 0}),
            ("camera_info_file", DEFAULT_CAMERA_INFO, "camera intrinsics YAML ('' = the "
             "camera_info topic, source topic only)", {}),
            ("tags_file", DEFAULT_TAGS, "tag map YAML", {}),
            ("calibration_file", DEFAULT_TAG_CALIBRATION, "tag calibration YAML", {}),
            ("design_file", DEFAULT_DESIGN, "design YAML of the observed chain", {}),
            ("frame_id", CAMERA_OPTICAL_FRAME, "frame_id of the images it publishes (the TF frame of /tf_static)", {}),
            ("debug_image", False, "also publish image_annotated", {}),
            ("width", 0, "frame width asked of the camera (source device; 0 = its own)", {"unit": "px", "minimum": 0}),
            ("height", 0, "frame height asked of the camera (source device; 0 = its own)",
             {"unit": "px", "minimum": 0}),
            ("pixel_format", "", "V4L2 FourCC asked of the camera, e.g. MJPG or YUYV (source device; '' = its own)",
             {}),
            ("fps", 0.0, "frame rate asked of the camera (source device; 0 = its own)", {"unit": "Hz", "minimum": 0.0}),
            ("allow_emulated_calibration", False, "accept the emulated camera's calibration files (meta.source: "
             "emulated) for source device or topic: only when the frames are rendered", {}))}
        p["device"] = declare_device(self)
        if p["source"] not in ("topic", "device", "video", "images"):
            raise ValueError(f"parameter source: must be topic, device, video or images, got {p['source']!r}")
        if p["source"] in ("video", "images") and not p["path"]:
            raise ValueError(f"parameter path: required for source {p['source']}")
        if p["source"] != "topic" and not p["camera_info_file"]:
            raise ValueError("parameter camera_info_file: required when the node owns the camera")
        resolve_calibration_inputs(p)
        self.p = p
        self.tally = Tally(self.get_logger())
        self._drops = DropLog(self.get_logger())
        self.estimator = None
        self.camera: CameraModel | None = None
        calibration = TagCalibration.from_yaml(p["calibration_file"])
        files = {"calibration_file": (p["calibration_file"], calibration.meta)}
        if p["camera_info_file"]:
            camera = CameraModel.from_yaml(p["camera_info_file"])
            files["camera_info_file"] = (p["camera_info_file"], camera.meta)
        if p["camera_info_file"]:
            self._use_camera(camera)
        # after every file is read: a broken file is reported as such, whatever its provenance
        check_provenance(p["source"], p["allow_emulated_calibration"], files)

        qos = contract.qos_profile
        self.joint_pub = self.create_publisher(JointState, "joint_states", qos("joint_states"))
        self.ee_pub = self.create_publisher(PointStamped, "end_effector", qos("end_effector"))
        self._owner = TopicOwner(self, ("joint_states", "end_effector"))  # a second source: WARN
        self.marker_pub = self.create_publisher(MarkerArray, "markers", qos("markers"))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos("/diagnostics"))
        self.debug_pub = self.create_publisher(Image, DEBUG_TOPIC, contract.qos_profile(DEBUG_TOPIC)) \
            if p["debug_image"] else None
        # The rig's and the emulated graph's robot model (no sim node there): the estimated chain
        # on /tf, the design on robot_description, the calibrated camera on /tf_static.
        self.chain_tf = ChainTf(self)
        self.chain_tf.set_design(read_design(p["design_file"]))
        self._static_tf = static_publisher(self, [camera_transform(calibration, self.get_clock().now().to_msg())])
        self.create_timer(1.0, self.publish_diagnostics)
        self._stop = threading.Event()
        self._thread = None
        if p["source"] == "topic":
            self.create_subscription(Image, "image_raw", self.on_image, qos("image_raw"))
            if not p["camera_info_file"]:
                self.create_subscription(CameraInfo, "camera_info", self.on_camera_info, qos("camera_info"))
        else:
            self.source = self._open_own_source()
            self.image_pub = self.create_publisher(Image, "image_raw", qos("image_raw"))
            self.info_pub = self.create_publisher(CameraInfo, "camera_info", qos("camera_info"))
            self._thread = threading.Thread(target=self.capture_loop, daemon=True)
            self._thread.start()
        self.get_logger().info(f"joint_estimator: source {p['source']} {p['path'] or ''}, tags {p['tags_file']}, "
                               f"calibration {p['calibration_file']}")

    def _open_own_source(self):
        """The device (asked for width, height, pixel_format, fps; what it is and what it
        refused logged), video or image folder of the parameters."""
        p, log = self.p, self.get_logger()
        if p["source"] != "device":
            return open_source(p["source"], p["path"])
        target = device_target(p["device"])
        which, warn = describe_device(target)
        (log.warning if warn else log.info)(which)
        source = open_source("device", device=target, expected_size=self.camera.size, settings=CameraSettings(
            p["width"], p["height"], p["pixel_format"], p["fps"]))
        got = source.got
        log.info(f"camera gives {got.width}x{got.height} px {got.pixel_format or '(no FourCC)'} at {got.fps:g} frames/s")
        if source.differs:
            log.warning(f"the camera refused: {'; '.join(source.differs)}")
        return source

    def _use_camera(self, camera: CameraModel):
        self.camera = camera
        self.estimator = estimator_from_files(camera, self.p["tags_file"], self.p["calibration_file"],
                                              self.p["design_file"])

    # -- inputs ------------------------------------------------------------------------
    def on_camera_info(self, msg: CameraInfo):
        try:
            camera = camera_from_msg(msg)
        except ValueError as exc:
            self.get_logger().warning(f"camera_info ignored: {exc}", throttle_duration_sec=5.0)
            return
        if self.camera is None or camera.size != self.camera.size or \
                not np.allclose(camera.camera_matrix, self.camera.camera_matrix) or \
                not np.allclose(camera.distortion[:4], self.camera.distortion[:4]):
            self._use_camera(camera)

    def on_image(self, msg: Image):
        # From the header alone: an oversized frame is never copied or converted.
        too_large = frame_size_problem(msg.width, msg.height, len(msg.data))
        if too_large:
            self.tally.unusable_frame("oversize", too_large)
            return
        try:
            frame = image_to_array(msg)
        except ValueError as exc:
            self.tally.unusable_frame("bad_image", str(exc))
            return
        self.process(frame, Time.from_msg(msg.header.stamp))

    def capture_loop(self):
        period = 1.0 / self.p["frame_rate"] if self.p["frame_rate"] > 0 else 0.0
        while not self._stop.is_set() and self.joint_pub.get_subscription_count() < self.p["wait_for_subscribers"]:
            time.sleep(0.05)
        next_time = time.monotonic()
        unreadable = 0
        while not self._stop.is_set():
            frame, stamp_s = self.source.read()
            if self.source.unreadable != unreadable:
                unreadable = self.source.unreadable
                self.get_logger().warning(f"{self.source.last_unreadable}: not a readable image, skipped "
                                          f"({unreadable} so far)", throttle_duration_sec=1.0)
            if frame is None:
                self.get_logger().info(f"end of {self.p['source']} after {self.tally.frames} frames"
                                       + (f", {unreadable} unreadable file(s) skipped" if unreadable else ""))
                break
            too_large = frame_size_problem(frame.shape[1], frame.shape[0], frame.nbytes)
            if too_large:
                self.tally.unusable_frame("oversize", too_large)
                continue
            stamp = Time(nanoseconds=int(stamp_s * 1e9))
            header_stamp = stamp.to_msg()
            self.image_pub.publish(array_to_image(frame, header_stamp, self.p["frame_id"]))
            self.info_pub.publish(camera_info_msg(self.camera, header_stamp, self.p["frame_id"]))
            self.process(frame, stamp)
            if period:
                next_time += period
                time.sleep(max(0.0, next_time - time.monotonic()))
        self.source.close()

    # -- per frame ---------------------------------------------------------------------
    def process(self, frame: np.ndarray, stamp: Time):
        if self.estimator is None:
            self.tally.unusable_frame("no_camera_info", "no usable camera_info received yet")
            return
        if frame.shape[1] != self.camera.width or frame.shape[0] != self.camera.height:
            self.tally.unusable_frame("size_mismatch", f"frame is {frame.shape[1]}x{frame.shape[0]} px, camera_info "
                                                       f"says {self.camera.width}x{self.camera.height}")
            return
        est = self.estimator.estimate(frame)
        if est.ok and not all_finite(est.joint_angles, est.end_effector):
            # The last line: no state topic carries NaN or inf (the estimator checks too).
            self._drops.drop("joint_states and end_effector", "the estimate holds a non-finite value")
            est = dataclasses.replace(est, ok=False, failure=IMPLAUSIBLE,
                                      reason="estimate not finite, not published")
        self.tally.count(est)
        if est.ok:
            self.publish_estimate(est, stamp.to_msg())
        if self.debug_pub is not None:
            self.debug_pub.publish(array_to_image(annotate(frame, est), stamp.to_msg(), self.p["frame_id"]))

    def publish_estimate(self, est: Estimate, stamp):
        js = JointState()
        js.header.stamp = stamp
        js.header.frame_id = BASE_FRAME
        js.name = joint_names(len(est.joint_angles))
        js.position = [float(v) for v in est.joint_angles]
        self.joint_pub.publish(js)
        ee = PointStamped()
        ee.header = js.header
        ee.point = Point(x=float(est.end_effector[0]), y=float(est.end_effector[1]), z=0.0)
        self.ee_pub.publish(ee)
        self.marker_pub.publish(chain_markers(est.joint_angles, self.estimator.link_lengths, stamp))
        self.chain_tf.update(est.joint_angles)
        self.chain_tf.publish(stamp)

    def publish_diagnostics(self):
        t = self.tally
        level = DiagnosticStatus.OK if t.frames == t.published else DiagnosticStatus.WARN
        if t.frames and t.published == 0:
            level = DiagnosticStatus.ERROR
        source = getattr(self, "source", None)
        unreadable = source.unreadable if source is not None else 0
        last_unreadable = source.last_unreadable if source is not None else ""
        shared = self._owner.summary()
        problems = [f"{unreadable} unreadable input file(s) skipped, the last {last_unreadable}" if unreadable else "",
                    f"a second publisher of {shared}" if shared else ""]
        if any(problems):
            level = max(level, DiagnosticStatus.WARN)
        status = DiagnosticStatus(level=level, name="tentacle_vision: joint_estimator", hardware_id=self.p["frame_id"],
                                  message="; ".join(m for m in (t.last_reason, *problems) if m) or "tracking")
        status.values = [KeyValue(key=k, value=str(v)) for k, v in (
            *t.values(), ("unreadable_files", unreadable), ("last_unreadable_file", last_unreadable),
            ("other_publishers", shared))]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def close(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def declare_device(node) -> int | str:
    """Parameter ``device``: a V4L2 device path or an index (``-p device:=0`` arrives as an
    integer, ``-p device:=/dev/video2`` as a string; both are taken)."""
    description = "V4L2 camera (source device): a path (/dev/v4l/by-id/..., /dev/video2) or an index"
    try:
        return declare(node, "device", "0", description)
    except ParameterError:
        value = node.get_parameter("device").value
        if type(value) is int and value >= 0:
            return value
        raise ParameterError(f"device: must be a V4L2 device path or an integer index >= 0, got {value!r}") from None


def resolve_calibration_inputs(p: dict) -> None:
    """The file parameters found (shipped defaults from any directory), ``$TENTAMORPH_HOME/``
    expanded; a missing calibration file names the command that makes it."""
    for name in MAKES:
        p[name] = expand_state_home(p[name])
    try:
        resolve_inputs(p, FILE_PARAMS, "parameter {}")
    except InputNotFoundError as exc:
        made_by = next((cmd for name, cmd in MAKES.items() if str(exc).startswith(f"parameter {name}:")), "")
        raise InputNotFoundError(f"{exc}; make it with {made_by}" if made_by else str(exc)) from None


def camera_transform(calibration: TagCalibration, stamp):
    """base -> camera_optical_frame (a TransformStamped): the camera where the tag calibration
    saw it; its ``camera_from_plane`` is the base frame in the camera's optical frame."""
    translation, quaternion = inverse_transform(calibration.camera_from_plane)
    return transform(BASE_FRAME, CAMERA_OPTICAL_FRAME, translation, quaternion, stamp)


def chain_markers(joint_angles, link_lengths, stamp) -> MarkerArray:
    """The estimated chain as a line strip with joint spheres, in frame base (m)."""
    pts = forward_kinematics(np.asarray(joint_angles), np.asarray(link_lengths))
    line = Marker(ns="vision_chain", id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    joints = Marker(ns="vision_chain", id=1, type=Marker.SPHERE_LIST, action=Marker.ADD)
    for m, scale, rgb in ((line, 0.008, (0.1, 0.6, 1.0)), (joints, 0.016, (1.0, 0.5, 0.1))):
        m.header.stamp = stamp
        m.header.frame_id = BASE_FRAME
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.color.r, m.color.g, m.color.b, m.color.a = (*rgb, 1.0)
        m.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in pts]
    return MarkerArray(markers=[line, joints])


def annotate(frame: np.ndarray, est: Estimate) -> np.ndarray:
    """The frame with the detected tags outlined and the result written on it."""
    out = frame.copy() if frame.ndim == 3 else cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    for tag_id, c in est.corners.items():
        cv2.polylines(out, [np.round(c * 16).astype(np.int32)], True, (0, 200, 0), 1, cv2.LINE_AA, shift=4)
        cv2.putText(out, str(tag_id), tuple(int(v) for v in c[0]), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 255), 1)
    text = "theta " + " ".join(f"{v:+.3f}" for v in est.joint_angles) if est.ok else est.reason
    cv2.putText(out, text, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255) if not est.ok else (255, 0, 0), 1)
    return out


def main(args=None):
    # Bad configuration (ValueError, OSError, SourceError): say which, exit 1.
    return spin_node(JointEstimatorNode, "joint_estimator", (ValueError, OSError, SourceError), args)


if __name__ == "__main__":
    sys.exit(main())
