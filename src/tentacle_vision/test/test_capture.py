"""tentacle-vision-calibrate capture, and the calibration workflow on a factory-fresh emulated
camera: render_publisher with intrinsics unlike the shipped file and an uncalibrated camera_info,
board views and the straight chain captured from its image topic, intrinsics and tags calibrated
from them. The shipped files are measurably wrong on that camera, the calibrated ones right."""
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml
from sensor_msgs.msg import CameraInfo

from tentacle_model import end_effector
from tentacle_vision.camera import CameraModel
from tentacle_vision.estimator import estimator_from_files
from tentacle_sim.renderer import Renderer, Scene

NS = ["--ros-args", "-r", "__ns:=/tentacle"]
CLI = Path(sys.prefix) / "bin" / "tentacle-vision-calibrate"
REPO = Path(__file__).resolve().parents[3]
SHIPPED = REPO / "config" / "vision"
# a webcam-like camera: 4 % longer focal length, principal point off centre, barrel distortion
TRUE_K = [625.0, 622.0, 327.5, 236.0]
TRUE_D = [-0.12, 0.05, 0.0, 0.0, 0.0]
CAMERA_PARAMS = ("-p", f"intrinsics:={TRUE_K}", "-p", f"distortion:={TRUE_D}", "-p", "publish_intrinsics:=false")


def calibrate(*args, timeout=60):
    return subprocess.run([str(CLI), *map(str, args)], capture_output=True, text=True, timeout=timeout)


def tip_errors(camera_file, calibration_file, scene, design, thetas):
    """(N,) end-effector errors, m, of the estimator with these files on the true camera's frames."""
    est = estimator_from_files(CameraModel.from_yaml(camera_file), SHIPPED / "tags.yaml", calibration_file,
                               REPO / "config" / "designs" / "paper_initial.yaml")
    renderer, out = Renderer(scene), []
    for k, theta in enumerate(thetas):
        e = est.estimate(renderer.render(theta, seed=k))
        est.reset()
        out.append(np.linalg.norm(e.end_effector - end_effector(theta, design.link_lengths)) if e.ok else np.inf)
    return np.array(out)


def test_calibrating_a_factory_fresh_camera_from_its_topic(launch, ros, inbox, tmp_path, layout, design,
                                                           visible_configurations):
    infos = inbox(CameraInfo, "camera_info")
    board = launch("tentacle_sim", "render_publisher", *NS, *CAMERA_PARAMS, "-p", "board_views:=20",
                   "-p", "max_rate:=20.0")
    got = calibrate("capture", "--source", "topic", "--out", tmp_path / "board", "--count", 15,
                    "--interval", 0.06, "--timeout", 30)
    assert got.returncode == 0, got.stderr + board.output()
    assert len(list((tmp_path / "board").glob("frame_*.png"))) == 15
    ros.wait_for(lambda: len(infos) >= 1, 20, "render_publisher's camera_info")
    assert all(v == 0 for v in infos.items[-1].k) and infos.items[-1].width == 640  # uncalibrated, as a driver
    assert board.stop() == 0
    fit = calibrate("intrinsics", "--images", tmp_path / "board" / "*.png", "--output", tmp_path / "camera.yaml")
    assert fit.returncode == 0, fit.stderr
    cam = CameraModel.from_yaml(tmp_path / "camera.yaml")
    k = cam.camera_matrix
    assert np.allclose([k[0, 0], k[1, 1], k[0, 2], k[1, 2]], TRUE_K, atol=3.0), k
    assert abs(cam.distortion[0] - TRUE_D[0]) < 0.02 and cam.meta["source"] == "calibrated"

    (tmp_path / "straight.csv").write_text("t,joint_1,joint_2,joint_3\n0,0,0,0\n0.1,0,0,0\n")
    chain = launch("tentacle_sim", "render_publisher", *NS, *CAMERA_PARAMS, "-p",
                   f"trajectory_file:={tmp_path / 'straight.csv'}", "-p", "loop:=true")
    got = calibrate("capture", "--source", "topic", "--out", tmp_path / "straight", "--count", 3,
                    "--interval", 0.15, "--timeout", 30)
    assert got.returncode == 0, got.stderr + chain.output()
    assert chain.stop() == 0
    tags = calibrate("tags", "--image", *sorted((tmp_path / "straight").glob("*.png")), "--camera",
                     tmp_path / "camera.yaml", "--output", tmp_path / "tag_calibration.yaml")
    assert tags.returncode == 0, tags.stderr
    meta = yaml.safe_load((tmp_path / "tag_calibration.yaml").read_text())["meta"]
    assert meta["source"] == "calibrated" and meta["tag_ids"] == [0, 1, 2, 3]

    truth = CameraModel(640, 480, [[TRUE_K[0], 0, TRUE_K[2]], [0, TRUE_K[1], TRUE_K[3]], [0, 0, 1]], TRUE_D)
    scene = Scene(truth, layout, np.asarray(design.link_lengths))
    thetas = visible_configurations(Renderer(scene), 12, seed=2, scale=0.6)
    shipped = tip_errors(SHIPPED / "camera_info.yaml", SHIPPED / "tag_calibration.yaml", scene, design, thetas)
    calibrated = tip_errors(tmp_path / "camera.yaml", tmp_path / "tag_calibration.yaml", scene, design, thetas)
    print(f"tip error median: shipped files {np.median(shipped) * 1e3:.2f} mm, calibrated "
          f"{np.median(calibrated) * 1e3:.2f} mm (max {calibrated.max() * 1e3:.2f} mm)")
    assert np.median(shipped) > 0.005, shipped       # the shipped file is measurably wrong here
    assert calibrated.max() < 0.0015, calibrated       # the calibrated ones are right


def test_capture_from_a_video_file_and_its_failures(tmp_path, renderer, scene):
    writer = cv2.VideoWriter(str(tmp_path / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, scene.camera.size)
    for k in range(5):
        writer.write(renderer.render(np.zeros(3), seed=k))
    writer.release()
    got = calibrate("capture", "--source", "video", "--path", tmp_path / "clip.avi", "--out", tmp_path / "v",
                    "--count", 4)
    assert got.returncode == 0 and "wrote 4 frames" in got.stdout, got.stderr
    frame = cv2.imread(str(tmp_path / "v" / "frame_0003.png"))
    assert frame.shape == (480, 640, 3)
    short = calibrate("capture", "--source", "video", "--path", tmp_path / "clip.avi", "--out", tmp_path / "w",
                      "--count", 9)
    assert short.returncode == 1 and "5 of 9 frames" in short.stderr, short.stderr
    silent = calibrate("capture", "--source", "topic", "--topic", "/nobody/image_raw", "--out", tmp_path / "t",
                       "--count", 2, "--timeout", 1.5)
    assert silent.returncode == 1 and "0 of 2 frames within 1.5 s (topic /nobody/image_raw)" in silent.stderr
    no_camera = calibrate("capture", "--device", "/dev/v4l/by-id/no-such-camera", "--out", tmp_path / "d")
    assert no_camera.returncode == 1 and "device: /dev/v4l/by-id/no-such-camera does not exist" in no_camera.stderr
    bad = calibrate("capture", "--source", "video", "--path", tmp_path / "clip.avi", "--out", tmp_path / "b",
                    "--count", 0)
    assert bad.returncode == 1 and "--count: must be an integer >= 1, got 0" in bad.stderr
