"""Calibration round trips on rendered frames: ChArUco intrinsics, tag offsets and base frame."""
import dataclasses
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tentacle_model import end_effector
from tentacle_vision.calibration import (BoardSpec, CalibrationError, calibrate_intrinsics, calibrate_tags,
                                         nominal_calibration)
from tentacle_vision.camera import CameraModel
from tentacle_vision.estimator import JointEstimator
from tentacle_vision.layout import TagCalibration
from tentacle_sim.render_cli import board_views
from tentacle_sim.renderer import Renderer


def test_intrinsics_recovered_from_rendered_charuco_views(config_dir):
    truth = CameraModel(640, 480, [[612.0, 0, 327.0], [0, 608.0, 236.0], [0, 0, 1]], [-0.12, 0.05, 0.0, 0.0, 0.0])
    spec = BoardSpec.from_yaml(config_dir / "charuco_board.yaml")
    frames, _ = board_views(spec, truth, 14, seed=3)
    res = calibrate_intrinsics(frames, spec)
    k, d = res.camera.camera_matrix, res.camera.distortion
    assert res.views_used == 14 and res.rms_px < 0.3
    assert abs(k[0, 0] / 612 - 1) < 0.005 and abs(k[1, 1] / 608 - 1) < 0.005
    assert abs(k[0, 2] - 327) < 2 and abs(k[1, 2] - 236) < 2
    assert abs(d[0] + 0.12) < 0.02
    # k1 and k2 trade off against each other; what matters is the lens model: a ray
    # through any pixel of the frame (corners included) projects back to within 1 px
    grid = np.stack(np.meshgrid(np.linspace(0, 639, 9), np.linspace(0, 479, 7)), -1).reshape(-1, 2)
    rays = np.hstack([truth.undistort_normalized(grid), np.ones((len(grid), 1))])
    back, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k, d)
    assert np.abs(back.reshape(-1, 2) - grid).max() < 1.5


def test_intrinsics_cli_writes_camera_info(tmp_path, config_dir):
    truth = CameraModel(640, 480, [[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    frames, _ = board_views(BoardSpec.from_yaml(config_dir / "charuco_board.yaml"), truth, 6, seed=4)
    for k, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"board_{k}.png"), f)
    out = tmp_path / "camera_info.yaml"
    cli = Path(sys.prefix) / "bin" / "tentacle-vision-calibrate"
    run = subprocess.run([str(cli), "intrinsics", "--images", str(tmp_path / "board_*.png"), "--board",
                          str(config_dir / "charuco_board.yaml"), "--output", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    cam = CameraModel.from_yaml(out)
    assert abs(cam.fx - 600) < 6 and "reprojection RMS" in out.read_text()
    bad = subprocess.run([str(cli), "intrinsics", "--images", str(tmp_path / "nothing_*.png")],
                         capture_output=True, text=True)
    assert bad.returncode == 1 and "--images: no file matches" in bad.stderr


def test_too_few_board_views_is_an_error(config_dir):
    with pytest.raises(CalibrationError, match="need at least 4 views"):
        calibrate_intrinsics([np.full((480, 640), 128, np.uint8)] * 5, BoardSpec.from_yaml(config_dir / "charuco_board.yaml"))


def test_tag_calibration_finds_mounting_errors(scene, design):
    """Tags glued a few mm and degrees off, camera tilted: the estimator with the measured
    calibration is right, with the nominal one it is off by the mounting error."""
    errors = {0: (0.002, -0.001, 0.03), 1: (-0.003, 0.002, -0.04), 2: (0.001, 0.003, 0.05), 3: (0.002, -0.002, -0.03)}
    rig = dataclasses.replace(scene, mounting_errors=errors, camera_tilt=(-0.06, 0.04), camera_height=0.58)
    renderer = Renderer(rig)
    res = calibrate_tags([renderer.render(np.zeros(3), seed=21 + k) for k in range(5)], rig.camera, rig.layout,
                         design.link_lengths)
    assert res.rms_px < 0.3 and res.straightness < 0.003
    # the measured plane is the true one (the calibration's plane frame is the base frame);
    # its tilt about the chain's axis rests on the tags' 30 mm width only, hence 0.02 rad
    truth = rig.camera_from_base()
    assert np.allclose(res.calibration.camera_from_plane[:3, 2], truth[:3, 2], atol=0.02)
    assert np.allclose(res.calibration.camera_from_plane[:3, 3], truth[:3, 3], atol=2e-3)
    nominal = nominal_calibration(rig.layout, design.link_lengths, truth)
    measured = JointEstimator(rig.camera, rig.layout, res.calibration, design.link_lengths, design.joint_limits)
    naive = JointEstimator(rig.camera, rig.layout, nominal, design.link_lengths, design.joint_limits)
    good, biased, ee = [], [], []
    for k, theta in enumerate(np.array([[0.5, -0.3, 0.7], [-0.4, 0.6, -0.2], [0.2, 0.2, 0.2], [-0.6, -0.5, 0.4],
                                        [0.0, 0.8, -0.9], [0.3, -0.7, -0.3]])):
        frame = renderer.render(theta, seed=30 + k)
        out, bad = measured.estimate(frame), naive.estimate(frame)
        assert out.ok and bad.ok, (out.reason, bad.reason)
        good.append(out.joint_angles - theta)
        biased.append(bad.joint_angles - theta)
        ee.append(np.linalg.norm(out.end_effector - end_effector(theta, design.link_lengths)))
    assert np.median(np.abs(good)) < 0.005 and np.abs(good).max() < 0.02
    # joint 1's place is known only through the base tag's configured mounting, which is
    # 2.2 mm off here: the end effector in frame base inherits that
    assert np.median(ee) < 0.004
    expected_bias = np.diff([errors[i][2] for i in (0, 1, 2, 3)])  # yaw error of tag j minus tag j-1
    assert np.allclose(np.mean(biased, 0), expected_bias, atol=0.006), np.mean(biased, 0)


def test_tag_calibration_refuses_a_bent_chain(scene, renderer, design):
    with pytest.raises(CalibrationError, match="hold the chain straight"):
        calibrate_tags(renderer.render([0.0, 0.2, 0.0], seed=1), scene.camera, scene.layout, design.link_lengths)
    with pytest.raises(CalibrationError, match=r"tags \[3\] not seen"):
        calibrate_tags(renderer.render(np.zeros(3), hidden_tags=(3,)), scene.camera, scene.layout, design.link_lengths)


def test_shipped_calibration_matches_the_emulated_rig(scene, renderer, design, config_dir):
    """config/vision/tag_calibration.yaml is what the calibration measures on the default
    scene (so the emulated rig and the shipped config agree)."""
    shipped = TagCalibration.from_yaml(config_dir / "tag_calibration.yaml")
    fresh = calibrate_tags(renderer.render(np.zeros(3), seed=7), scene.camera, scene.layout,
                           design.link_lengths).calibration
    assert np.allclose(shipped.camera_from_plane, fresh.camera_from_plane, atol=1e-9)
    assert np.allclose(shipped.joint_offsets, fresh.joint_offsets, atol=1e-9)
    assert np.allclose(shipped.camera_from_plane, scene.camera_from_base(), atol=2e-3)
