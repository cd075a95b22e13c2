"""render_publisher: the emulated overhead camera.

Renders the chain (tentacle_sim.renderer) and publishes image_raw (bgr8) with
camera_info. Joint angles come either from ``trajectory_file`` (CSV t,joint_1,...,
played at its own times, stamped with the time of rendering; ``loop`` to repeat) or,
when that is empty, from a JointState subscription on ``joint_states`` (remap it to the
truth's topic, e.g. ``-r joint_states:=sim/joint_states``): each message is rendered
and the frame stamped with the message's stamp, so estimates can be matched to truth.

The camera it renders with is ``camera_info_file``'s, with ``intrinsics`` [fx, fy, cx, cy] (px)
and ``distortion`` (plumb_bob k1 k2 p1 p2 k3) in place of the file's where given: a factory-fresh
emulated rig's camera differs from the shipped file, as a real camera always does.
``publish_intrinsics`` false publishes camera_info as an uncalibrated camera driver does (K,
P and D zero), so the true intrinsics can only be had by calibrating. ``board_views`` N > 0
publishes, instead of the chain, a cycle of N views of the ChArUco board (``board_file``) at
``max_rate``: the emulated stand-in for waving the board in front of the camera
(tentacle-vision-calibrate capture, then intrinsics).

Parameters (defaults): camera_info_file (config/vision/camera_info.yaml), tags_file
(config/vision/tags.yaml), design_file (config/designs/paper_initial.yaml),
camera_height (0.6 m), camera_x (0.17 m), camera_y (0.0 m), tilt_x, tilt_y (0.0 rad),
noise_sigma (2.0 grey levels), blur_sigma (0.6 px), seed (0), trajectory_file (''),
loop (false), max_rate (30.0 Hz: subscription mode renders at most this often),
frame_id (camera), intrinsics ([]), distortion ([]), publish_intrinsics (true), board_views (0),
board_file (config/vision/charuco_board.yaml). The file parameters follow :func:`tentacle_model.paths.resolve_input`
(working directory, then the shipping package's share directory).
"""
from __future__ import annotations

import dataclasses
import sys
import time

import cv2
import numpy as np
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import CameraInfo, Image, JointState

from tentacle_interfaces import contract
from tentacle_model.frames import CAMERA_OPTICAL_FRAME
from tentacle_model.names import joint_names
from tentacle_model.paths import (DEFAULT_BOARD, DEFAULT_CAMERA_INFO, DEFAULT_DESIGN, DEFAULT_TAGS, DESIGNS, VISION,
                                  resolve_inputs)
from tentacle_ros.node_main import spin_node
from tentacle_ros.params import declare

from tentacle_vision.calibration import BoardSpec
from tentacle_vision.camera import CameraModel
from tentacle_vision.images import array_to_image, camera_info_msg, uncalibrated_camera_info_msg
from .renderer import Renderer, scene_from_files
from .trajectory import TrajectoryError, load_trajectory


class RenderPublisher(Node):
    def __init__(self):
        super().__init__("render_publisher")
        p = {name: declare(self, name, default, description, **rule) for name, default, description, rule in (
            ("camera_info_file", DEFAULT_CAMERA_INFO, "camera intrinsics YAML", {}),
            ("tags_file", DEFAULT_TAGS, "tag map YAML (tag ids, sizes, poses on the links)", {}),
            ("design_file", DEFAULT_DESIGN, "design YAML of the rendered chain", {}),
            ("camera_height", 0.6, "height of the optical centre above the table", {"unit": "m", "positive": True}),
            ("camera_x", 0.17, "camera position x in frame base", {"unit": "m"}),
            ("camera_y", 0.0, "camera position y in frame base", {"unit": "m"}),
            ("tilt_x", 0.0, "camera rotation about its own x axis", {"unit": "rad"}),
            ("tilt_y", 0.0, "camera rotation about its own y axis", {"unit": "rad"}),
            ("noise_sigma", 2.0, "sensor noise, standard deviation", {"unit": "grey levels", "minimum": 0.0}),
            ("blur_sigma", 0.6, "Gaussian blur of the optics", {"unit": "px", "minimum": 0.0}),
            ("seed", 0, "seed of the sensor noise (plus the frame count)", {"minimum": 0}),
            ("trajectory_file", "", "CSV t,joint_1,... played at its own times ('' = render joint_states)", {}),
            ("loop", False, "repeat trajectory_file", {}),
            ("max_rate", 30.0, "joint_states mode renders at most this often", {"unit": "Hz", "minimum": 0.0}),
            ("frame_id", CAMERA_OPTICAL_FRAME, "frame_id of image_raw and camera_info (REP 103 optical frame)", {}),
            ("intrinsics", [], "[fx, fy, cx, cy] of the rendering camera in place of camera_info_file's "
             "([] = the file's)", {"unit": "px", "item_type": float}),
            ("distortion", [], "plumb_bob k1 k2 p1 p2 k3 of the rendering camera in place of the file's "
             "([] = the file's)", {"item_type": float}),
            ("publish_intrinsics", True, "camera_info carries the rendering intrinsics (false: K, P, D zero, "
             "as an uncalibrated camera driver publishes)", {}),
            ("board_views", 0, "publish a cycle of this many ChArUco board views instead of the chain "
             "(0 = the chain)", {"minimum": 0}),
            ("board_file", DEFAULT_BOARD, "ChArUco board YAML of board_views", {}))}
        resolve_inputs(p, {"camera_info_file": VISION, "tags_file": VISION, "design_file": DESIGNS,
                           "board_file": VISION}, "parameter {}")  # shipped defaults found from any directory
        self.p = p
        scene = scene_from_files(p["camera_info_file"], p["tags_file"], p["design_file"],
                                 camera_height=p["camera_height"], camera_xy=(p["camera_x"], p["camera_y"]),
                                 camera_tilt=(p["tilt_x"], p["tilt_y"]), noise_sigma=p["noise_sigma"],
                                 blur_sigma=p["blur_sigma"])
        self.scene = dataclasses.replace(scene, camera=rendering_camera(scene.camera, p["intrinsics"],
                                                                        p["distortion"]))
        self.renderer = Renderer(self.scene)
        self.num_joints = len(self.scene.link_lengths)
        self.frame_count = 0
        self.last_render = 0.0
        qos = contract.qos_profile
        self.image_pub = self.create_publisher(Image, "image_raw", qos("image_raw"))
        self.info_pub = self.create_publisher(CameraInfo, "camera_info", qos("camera_info"))
        if p["board_views"]:
            from .render_cli import board_views

            frames, _ = board_views(BoardSpec.from_yaml(p["board_file"]), self.scene.camera, p["board_views"],
                                    seed=p["seed"])
            self.board_frames = [cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) for f in frames]
            self.create_timer(1.0 / p["max_rate"] if p["max_rate"] > 0 else 0.1, self.on_board_timer)
        elif p["trajectory_file"]:
            self.times, self.angles = load_trajectory(p["trajectory_file"], self.num_joints)
            self.start = time.monotonic()
            period = float(np.min(np.diff(self.times))) if len(self.times) > 1 else 0.1
            self.create_timer(max(period, 1e-3), self.on_timer)
        else:
            self.create_subscription(JointState, "joint_states", self.on_joint_state, qos("joint_states"))
        what = f"{p['board_views']} board views" if p["board_views"] else \
            f"trajectory {p['trajectory_file']}" if p["trajectory_file"] else "joint_states"
        k = self.scene.camera.camera_matrix
        self.get_logger().info(f"render_publisher: rendering {what}; camera fx {k[0, 0]:g} fy {k[1, 1]:g} cx "
                               f"{k[0, 2]:g} cy {k[1, 2]:g} px, distortion {list(self.scene.camera.distortion)}")

    def publish(self, angles, stamp):
        self.publish_frame(self.renderer.render(angles, seed=self.p["seed"] + self.frame_count), stamp)

    def publish_frame(self, frame, stamp):
        self.frame_count += 1
        self.image_pub.publish(array_to_image(frame, stamp, self.p["frame_id"]))
        cam = self.scene.camera
        self.info_pub.publish(camera_info_msg(cam, stamp, self.p["frame_id"]) if self.p["publish_intrinsics"]
                              else uncalibrated_camera_info_msg(cam.width, cam.height, stamp, self.p["frame_id"]))

    def on_board_timer(self):
        frame = self.board_frames[self.frame_count % len(self.board_frames)]
        self.publish_frame(frame, self.get_clock().now().to_msg())

    def on_timer(self):
        t = time.monotonic() - self.start
        duration = self.times[-1] - self.times[0]
        if self.p["loop"] and duration > 0:
            t = t % duration
        t += self.times[0]
        if t > self.times[-1] and not self.p["loop"]:
            return
        angles = np.array([np.interp(t, self.times, self.angles[:, j]) for j in range(self.num_joints)])
        self.publish(angles, self.get_clock().now().to_msg())

    def on_joint_state(self, msg: JointState):
        names = joint_names(self.num_joints)
        try:
            index = [list(msg.name).index(n) for n in names]
            angles = np.array([msg.position[i] for i in index], dtype=np.float64)
        except (ValueError, IndexError):
            self.get_logger().warning(f"joint_states ignored: need positions of {names}, got names {list(msg.name)}",
                                      throttle_duration_sec=5.0)
            return
        if not np.all(np.isfinite(angles)):
            self.get_logger().warning("joint_states ignored: non-finite position", throttle_duration_sec=5.0)
            return
        now = time.monotonic()
        if self.p["max_rate"] > 0 and now - self.last_render < 1.0 / self.p["max_rate"]:
            return
        self.last_render = now
        stamp = msg.header.stamp if Time.from_msg(msg.header.stamp).nanoseconds else self.get_clock().now().to_msg()
        self.publish(angles, stamp)


def rendering_camera(camera: CameraModel, intrinsics, distortion) -> CameraModel:
    """``camera`` with ``intrinsics`` [fx, fy, cx, cy] (px) and ``distortion`` (plumb_bob) in
    place of its own where they are given ([] = not given); CameraError names a bad one."""
    if len(intrinsics) not in (0, 4):
        raise ValueError(f"parameter intrinsics: must be [] or [fx, fy, cx, cy] in px, got {list(intrinsics)}")
    k = camera.camera_matrix.copy()
    if len(intrinsics):
        k[0, 0], k[1, 1], k[0, 2], k[1, 2] = intrinsics
    return CameraModel(camera.width, camera.height, k, distortion if len(distortion) else camera.distortion,
                       name=camera.name)


def main(args=None):
    # Bad configuration (ValueError, OSError, TrajectoryError): say which, exit 1.
    return spin_node(RenderPublisher, "render_publisher", (ValueError, OSError, TrajectoryError), args)


if __name__ == "__main__":
    sys.exit(main())
