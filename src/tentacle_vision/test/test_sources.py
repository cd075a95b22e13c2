"""Frame sources the estimator owns: an image folder and a video file, read back for real."""
import cv2
import numpy as np
import pytest

from tentacle_vision.estimator import JointEstimator
from tentacle_vision.layout import TagCalibration
from tentacle_vision.sources import SourceError, open_source


def test_image_folder_is_read_in_sorted_order_and_estimated(tmp_path, renderer, scene, layout, design,
                                                            config_dir, visible_configurations):
    angles = visible_configurations(renderer, 3, seed=5)
    # Written out of order, with a non-image file in between: sorted names, images only.
    for k in (2, 0, 1):
        cv2.imwrite(str(tmp_path / f"frame_{k:03d}.png"), renderer.render(angles[k], seed=k))
    (tmp_path / "frame_001b.png").write_bytes(b"not an image")
    source = open_source("images", str(tmp_path / "frame_*.png"))
    estimator = JointEstimator(scene.camera, layout, TagCalibration.from_yaml(config_dir / "tag_calibration.yaml"),
                               design.link_lengths, design.joint_limits)
    seen = []
    while True:
        frame, stamp = source.read()
        if frame is None:
            break
        assert frame.shape == (scene.camera.size[1], scene.camera.size[0], 3) and stamp > 0
        est = estimator.estimate(frame)
        assert est.ok, est.reason
        seen.append(est.joint_angles)
    assert len(seen) == 3
    np.testing.assert_allclose(np.array(seen), angles, atol=0.02)
    assert (source.unreadable, source.last_unreadable) == (1, str(tmp_path / "frame_001b.png"))  # skipped, counted


def test_bad_sources_name_the_problem(tmp_path):
    with pytest.raises(SourceError, match="no image files match"):
        open_source("images", str(tmp_path / "*.png"))
    with pytest.raises(SourceError, match="cannot open video"):
        open_source("video", str(tmp_path / "missing.avi"))
    with pytest.raises(SourceError, match="source: must be"):
        open_source("webcam")


def test_a_capture_that_refuses_the_settings_is_read_back_and_checked(tmp_path, renderer, scene):
    """What a capture gives is read back after asking (a video file, like a camera that cannot
    change, keeps its 640x480): a differing size is a warning text, or an error against the
    camera_info size; the settings themselves are checked first."""
    from tentacle_vision.sources import CameraSettings, CaptureSource

    writer = cv2.VideoWriter(str(tmp_path / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, scene.camera.size)
    writer.write(renderer.render(np.zeros(3)))
    writer.release()
    wanted = CameraSettings(320, 240, "YUYV", 15.0)
    source = CaptureSource(str(tmp_path / "clip.avi"), wanted, device=False)
    assert (source.got.width, source.got.height) == (640, 480)
    assert source.differs[0] == "size 640x480 px (asked 320x240)" and any("YUYV" in d for d in source.differs)
    assert source.read()[0].shape == (480, 640, 3)
    source.close()
    with pytest.raises(SourceError, match=r"gives 640x480 px frames, camera_info is for 320x240 px"):
        CaptureSource(str(tmp_path / "clip.avi"), wanted, expected_size=(320, 240), device=False)
    with pytest.raises(SourceError, match="pixel_format: must be a 4-character V4L2 FourCC"):
        CameraSettings(pixel_format="MJPEG")
    with pytest.raises(SourceError, match="width, height: give both or neither"):
        CameraSettings(width=640)


def test_device_parameter_and_capture_stamps():
    from tentacle_vision.sources import capture_stamp, describe_device, device_target

    assert device_target(2) == 2 and device_target("2") == 2
    with pytest.raises(SourceError, match="device: /dev/v4l/by-id/usb-no-such-cam does not exist"):
        device_target("/dev/v4l/by-id/usb-no-such-cam")
    with pytest.raises(SourceError, match="must be a V4L2 device path"):
        device_target("")
    assert describe_device(4)[0].startswith("device 4 is /dev/video4")
    # a V4L2 buffer stamp 30 ms old on the monotonic clock: the capture was 30 ms before the grab
    assert capture_stamp(99_970.0, 100.0, 1_700_000_000.0) == pytest.approx(1_700_000_000.0 - 0.03)
    for not_monotonic in (0.0, 250_000.0, 1_000.0):  # none, in the future, minutes old: the grab time
        assert capture_stamp(not_monotonic, 100.0, 1_700_000_000.0) == 1_700_000_000.0
