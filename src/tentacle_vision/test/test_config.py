"""camera_info YAML, tag map and tag calibration files: round trips and clear errors."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from tentacle_vision.camera import CameraError, CameraModel
from tentacle_vision.layout import LayoutError, TagCalibration, TagLayout

CONFIG = Path(__file__).resolve().parents[3] / "config" / "vision"


def test_camera_info_yaml_round_trip_keeps_the_ros_layout(tmp_path):
    cam = CameraModel(800, 600, [[700.5, 0, 401.2], [0, 702.1, 298.7], [0, 0, 1]], [-0.1, 0.02, 1e-4, -2e-4, 0.0],
                      name="overhead")
    cam.to_yaml(tmp_path / "c.yaml", comment="test")
    raw = yaml.safe_load((tmp_path / "c.yaml").read_text())
    assert raw["image_width"] == 800 and raw["camera_name"] == "overhead"
    assert raw["camera_matrix"]["rows"] == 3 and raw["camera_matrix"]["cols"] == 3
    assert raw["distortion_model"] == "plumb_bob" and raw["distortion_coefficients"]["cols"] == 5
    assert raw["projection_matrix"]["data"][:3] == [700.5, 0.0, 401.2]
    back = CameraModel.from_yaml(tmp_path / "c.yaml")
    assert np.array_equal(back.camera_matrix, cam.camera_matrix) and np.array_equal(back.distortion, cam.distortion)


def test_shipped_camera_info_reads():
    cam = CameraModel.from_yaml(CONFIG / "camera_info.yaml")
    assert cam.size == (640, 480)


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("camera_matrix"), "missing field camera_matrix"),
    (lambda d: d["camera_matrix"].update(data=[1, 2, 3]), "camera_matrix.data must have 9 values"),
    (lambda d: d.update(image_width=-5), r"image_width: must be an integer > 0 \(px\), got -5"),
    (lambda d: d["camera_matrix"].update(data=[-600, 0, 320, 0, 600, 240, 0, 0, 1]), "fx, fy > 0"),
    (lambda d: d.update(distortion_model="equidistant"), "distortion_model"),
])
def test_bad_camera_info_names_the_field(change, message):
    d = CameraModel(640, 480, np.diag([600.0, 600.0, 1.0])).to_dict()
    change(d)
    with pytest.raises(CameraError, match=message):
        CameraModel.from_dict(d)


def tag_map(tmp_path, **changes):
    d = yaml.safe_load((CONFIG / "tags.yaml").read_text())
    d.update(changes)
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(d))
    return tmp_path / "t.yaml"


@pytest.mark.parametrize("changes, message", [
    ({"dictionary": "DICT_NOPE"}, "dictionary: 'DICT_NOPE' is not"),
    ({"tag_size": 0}, r"tag_size: must be a finite number > 0 \(m\), got 0"),
    ({"base_tag": {"id": 1, "pose": [0, 0, 0]}}, "tag ids: must be distinct"),
    ({"base_tag": {"id": 600, "pose": [0, 0, 0]}},
     "tag ids: each must be an integer >= 0 and <= 586 for DICT_APRILTAG_36h11, got 600"),
    ({"link_tags": [{"id": 1, "pose": [0.06, 0]}]}, r"link_tags\[0\].pose: must be 3 finite numbers"),
    ({"checks": {"max_tilt": -1}}, "checks.max_tilt: must be a finite number > 0, got -1"),
])
def test_bad_tag_map_names_the_field(tmp_path, changes, message):
    with pytest.raises(LayoutError, match=message):
        TagLayout.from_yaml(tag_map(tmp_path, **changes))


def test_tag_calibration_round_trip_and_errors(tmp_path):
    cal = TagCalibration.from_yaml(CONFIG / "tag_calibration.yaml")
    cal.to_yaml(tmp_path / "c.yaml")
    back = TagCalibration.from_yaml(tmp_path / "c.yaml")
    assert np.array_equal(back.camera_from_plane, cal.camera_from_plane)
    assert np.array_equal(back.joint_offsets, cal.joint_offsets)
    bad = yaml.safe_load((tmp_path / "c.yaml").read_text())
    bad["link_in_tag"] = bad["link_in_tag"][:2]
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(LayoutError, match="link_in_tag: must be one"):
        TagCalibration.from_yaml(tmp_path / "bad.yaml")


BROKEN = [
    (b"image_width: [640\nimage_height: 480\n", "not valid YAML: expected ',' or ']'"),
    (b"a:\n\t- 1\n", "not valid YAML: found character '\\t'"),
    (b"\xff\xfe\x00", "not a UTF-8 text file"),
]


def _one_line_naming(exc_info, path, problem):
    message = str(exc_info.value)
    assert "\n" not in message and f"{path}: {problem}" in message, message


@pytest.mark.parametrize("text, problem", BROKEN)
def test_broken_files_are_one_line_naming_the_file(tmp_path, text, problem):
    """Every file joint_estimator and render_publisher read: a syntax error, bad bytes or a
    missing file is a ValueError (the nodes' configuration error: exit 1, that one line)."""
    from tentacle_vision.yamlio import read_design

    path = tmp_path / "broken.yaml"
    path.write_bytes(text)
    for load, error in ((CameraModel.from_yaml, CameraError), (TagLayout.from_yaml, LayoutError),
                        (TagCalibration.from_yaml, LayoutError), (read_design, ValueError)):
        with pytest.raises(error) as info:
            load(path)
        _one_line_naming(info, path, problem)
        with pytest.raises(ValueError) as info:
            load(tmp_path / "missing.yaml")
        _one_line_naming(info, tmp_path / "missing.yaml", "cannot read (No such file or directory)")


@pytest.mark.parametrize("which", ["camera_file", "tags_file", "design_file"])
def test_render_publisher_files_are_one_line_naming_the_file(tmp_path, which):
    from tentacle_sim.renderer import scene_from_files

    files = {"camera_file": CONFIG / "camera_info.yaml", "tags_file": CONFIG / "tags.yaml",
             "design_file": CONFIG.parents[1] / "config" / "designs" / "paper_initial.yaml"}
    assert scene_from_files(**files).link_lengths.shape == (3,)
    for text, problem in BROKEN:
        files[which] = tmp_path / "broken.yaml"
        files[which].write_bytes(text)
        with pytest.raises(ValueError) as info:
            scene_from_files(**files)
        _one_line_naming(info, files[which], problem)


def test_trajectory_file_that_is_not_text(tmp_path):
    from tentacle_sim.trajectory import TrajectoryError, load_trajectory

    path = tmp_path / "t.csv"
    path.write_bytes(b"t,joint_1\n\xff\xfe\n")
    with pytest.raises(TrajectoryError) as info:
        load_trajectory(path)
    _one_line_naming(info, path, "not a UTF-8 text file")


@pytest.mark.parametrize("mutate", [
    lambda d: d["camera_matrix"].update(data=["a"] * 9),
    lambda d: d["camera_matrix"].update(data=[[1], [2, 3]]),
    lambda d: d["distortion_coefficients"].update(data={}),
    lambda d: d.update(image_width="640"),
])
def test_camera_file_with_wrong_types_names_the_file(tmp_path, mutate):
    d = yaml.safe_load((CONFIG / "camera_info.yaml").read_text())
    mutate(d)
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(CameraError) as info:
        CameraModel.from_yaml(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


def test_tag_map_and_calibration_errors_name_the_file(tmp_path):
    with pytest.raises(LayoutError) as info:
        TagLayout.from_yaml(tag_map(tmp_path, tag_size=-1))
    assert str(info.value).startswith(f"tag map {tmp_path / 't.yaml'}: tag_size: must be a finite number > 0 (m)")
    bad = yaml.safe_load((CONFIG / "tag_calibration.yaml").read_text())
    bad["joint_offsets"] = [float("nan")] * 3
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(LayoutError) as info:
        TagCalibration.from_yaml(tmp_path / "c.yaml")
    assert str(info.value).startswith(f"tag calibration {tmp_path / 'c.yaml'}: joint_offsets: every value")
