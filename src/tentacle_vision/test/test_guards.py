"""The calibration guards: emulated calibrations refused for a real camera, the tag calibration
checked against the tag map, the rig's $TENTAMORPH_HOME files named with the command that makes
them, and every rejected frame logged (throttled) and counted, in a real estimator process."""
import os
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Image

from tentacle_interfaces import contract
from tentacle_vision.layout import TagCalibration
from tentacle_model.paths import expand_state_home
from tentacle_vision.provenance import ProvenanceError, calibration_source, check_tags_match

REPO = Path(__file__).resolve().parents[3]
NS = ["--ros-args", "-r", "__ns:=/tentacle"]
SHIPPED_CAL = REPO / "config" / "vision" / "tag_calibration.yaml"


def test_the_shipped_files_say_they_are_the_emulated_cameras(config_dir):
    for name in ("camera_info.yaml", "tag_calibration.yaml"):
        meta = yaml.safe_load((config_dir / name).read_text())["meta"]
        assert meta["source"] == "emulated" and "allow_emulated_calibration" in meta["note"], name


def test_tag_calibration_must_match_the_tag_map():
    meta = TagCalibration.from_yaml(SHIPPED_CAL).meta
    check_tags_match(meta, (0, 1, 2, 3), 0.03, "cal.yaml", "tags.yaml")  # the shipped pair
    with pytest.raises(ProvenanceError, match=r"cal.yaml was measured with tags \[0, 1, 2, 3\] of 30 mm, "
                                              r"the tag map tags.yaml has tags \[0, 1, 2, 5\] of 30 mm"):
        check_tags_match(meta, (0, 1, 2, 5), 0.03, "cal.yaml", "tags.yaml")
    with pytest.raises(ProvenanceError, match=r"tags \[0, 1, 2, 3\] of 40 mm"):
        check_tags_match(meta, (0, 1, 2, 3), 0.04, "cal.yaml", "tags.yaml")
    with pytest.raises(ProvenanceError, match="meta.tag_ids and meta.tag_size are not recorded"):
        check_tags_match({}, (0, 1, 2, 3), 0.03, "cal.yaml", "tags.yaml")
    with pytest.raises(ProvenanceError, match="meta.source must be one of emulated, calibrated, got 'real'"):
        calibration_source({"source": "real"}, "cal.yaml")
    assert expand_state_home("$TENTAMORPH_HOME/vision/x.yaml") == os.path.join(os.environ["TENTAMORPH_HOME"], "vision/x.yaml")


def _one_line_exit(node, *needles):
    assert node.proc.wait(30) == 1
    out = node.output()
    assert "Traceback" not in out, out
    lines = [line for line in out.splitlines() if line.startswith("joint_estimator: ")]
    assert len(lines) == 1 and all(n in lines[0] for n in needles), out
    return lines[0]


def test_emulated_calibration_is_refused_for_a_device_or_a_topic_unless_allowed(launch):
    for source in ("topic", "device"):
        node = launch("tentacle_vision", "joint_estimator", *NS, "-p", f"source:={source}")
        _one_line_exit(node, "is the emulated camera's calibration (meta.source: emulated)",
                       f"(source {source})", "tentacle-vision-calibrate", "allow_emulated_calibration:=true")


def test_the_rig_graphs_home_files_name_the_command_that_makes_them(launch, tmp_path):
    home_args = ("-p", "source:=device", "-p", "camera_info_file:=$TENTAMORPH_HOME/vision/camera_info.yaml",
                 "-p", "calibration_file:=$TENTAMORPH_HOME/vision/tag_calibration.yaml")
    node = launch("tentacle_vision", "joint_estimator", *NS, *home_args, env={"TENTAMORPH_HOME": str(tmp_path)})
    _one_line_exit(node, "parameter camera_info_file:", str(tmp_path / "vision" / "camera_info.yaml"),
                   "tentacle-vision-calibrate intrinsics")
    # with the intrinsics there, the missing tag calibration is named next
    (tmp_path / "vision").mkdir()
    camera = yaml.safe_load((REPO / "config" / "vision" / "camera_info.yaml").read_text())
    camera["meta"] = {"source": "calibrated"}
    (tmp_path / "vision" / "camera_info.yaml").write_text(yaml.safe_dump(camera))
    node = launch("tentacle_vision", "joint_estimator", *NS, *home_args, env={"TENTAMORPH_HOME": str(tmp_path)})
    _one_line_exit(node, "parameter calibration_file:", "tentacle-vision-calibrate tags")


def test_a_tag_map_other_than_the_calibrations_stops_the_estimator(launch, tmp_path, config_dir):
    tags = yaml.safe_load((config_dir / "tags.yaml").read_text())
    tags["tag_size"] = 0.04
    (tmp_path / "tags40.yaml").write_text(yaml.safe_dump(tags))
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=topic", "-p",
                  "allow_emulated_calibration:=true", "-p", f"tags_file:={tmp_path / 'tags40.yaml'}")
    _one_line_exit(node, "tags [0, 1, 2, 3] of 30 mm", f"{tmp_path / 'tags40.yaml'} has tags [0, 1, 2, 3] of 40 mm")


def test_rejected_frames_are_logged_once_per_kind_and_counted(launch, ros, inbox):
    """Frames of the wrong size, of an unknown encoding and without tags: each kind counted on
    /diagnostics and logged with its reason and count, once within the 5 s throttle."""
    pub = ros.node.create_publisher(Image, "/tentacle/image_raw", contract.qos_profile("image_raw"))
    diags = inbox(DiagnosticArray, "/diagnostics")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=topic", "-p",
                  "allow_emulated_calibration:=true")
    ros.wait_for(lambda: pub.get_subscription_count() >= 1, 20, "the estimator subscribed to image_raw")
    small = Image(width=320, height=240, encoding="mono8", step=320, data=bytes(320 * 240))
    odd = Image(width=640, height=480, encoding="bgr16", step=640 * 6, data=bytes(640 * 480 * 6))
    blank = Image(width=640, height=480, encoding="mono8", step=640, data=bytes([128]) * (640 * 480))
    sent = {"size_mismatch": 6, "bad_image": 4, "missing_tag": 3}

    def send_all():
        for msg, n in ((small, sent["size_mismatch"]), (odd, sent["bad_image"]), (blank, sent["missing_tag"])):
            for _ in range(n):
                pub.publish(msg)

    started = time.monotonic()
    send_all()  # best effort: resend until one full round is counted
    ros.wait_for(lambda: diags.estimator_values().get("rejected_size_mismatch", "0") != "0" or send_all(), 20,
                 "size mismatches counted", interval=0.5)
    d = diags.estimator_values()
    for kind in sent:
        assert int(d[f"rejected_{kind}"]) >= 1, d
    assert int(d["unusable_frames"]) == int(d["rejected_size_mismatch"]) + int(d["rejected_bad_image"])
    assert d["published"] == "0"
    out = node.output()
    most = 1 + int((time.monotonic() - started) // 5.0)  # one line per kind per 5 s
    lines = {kind: [line for line in out.splitlines() if f"frame rejected ({kind}): " in line] for kind in sent}
    assert 1 <= len(lines["size_mismatch"]) <= most and "frame is 320x240 px, camera_info says 640x480" in \
        lines["size_mismatch"][0] and "such frame(s) so far" in lines["size_mismatch"][0], out
    assert 1 <= len(lines["bad_image"]) <= most and "image.encoding: 'bgr16' is not supported" in lines["bad_image"][0], out
    assert 1 <= len(lines["missing_tag"]) <= most and "not seen" in lines["missing_tag"][0], out
    assert node.alive() and node.stop() == 0
