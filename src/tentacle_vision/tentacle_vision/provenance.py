"""Where a vision calibration comes from, and the guards that keep the wrong one off a camera.

The shipped ``camera_info.yaml`` and ``tag_calibration.yaml`` are the emulated (rendered)
camera's: their ``meta.source`` is ``emulated``. ``tentacle-vision-calibrate`` writes
``meta.source: calibrated``; a camera_info YAML without ``meta`` (ROS camera_calibration's) counts
as calibrated. A real camera never matches the emulated file, so the estimator refuses an
emulated calibration for a camera of its own (``source: device``) or a camera driver's topic
(``source: topic``) unless ``allow_emulated_calibration`` says the camera is the rendered one.

A tag calibration records the tag ids and tag size it was measured with (``meta.tag_ids``,
``meta.tag_size``); used with another tag map it would assign offsets to the wrong tags, so
both are checked against the tag map in use.

Calibration file parameters may start with ``$TENTAMORPH_HOME/`` (the rig graph's do): it
stands for :func:`tentacle_model.paths.user_output_dir`'s base, also when the variable is unset
(``${ROS_HOME:-~/.ros}/tentamorph``), where ``tentacle-vision-calibrate`` writes.
"""
from __future__ import annotations

import math

EMULATED = "emulated"
CALIBRATED = "calibrated"
SOURCES = (EMULATED, CALIBRATED)

#: the command that makes each calibration file, for the message when one is missing
MAKES = {
    "camera_info_file": "tentacle-vision-calibrate capture --out captures --count 40 (wave the ChArUco board), "
                        "then tentacle-vision-calibrate intrinsics --images 'captures/*.png'",
    "calibration_file": "tentacle-vision-calibrate capture --out straight --count 3 (chain held straight), "
                        "then tentacle-vision-calibrate tags --image straight/*.png",
}


class ProvenanceError(ValueError):
    """A calibration that must not be used here; the message names the file and the fix."""


def calibration_source(meta: dict, what: str) -> str:
    """``meta.source`` of a calibration file (``calibrated`` when it has none).

    Raises ProvenanceError when it is not one of :data:`SOURCES`.
    """
    source = meta.get("source", CALIBRATED)
    if source not in SOURCES:
        raise ProvenanceError(f"{what}: meta.source must be one of {', '.join(SOURCES)}, got {source!r}")
    return source


def check_provenance(frame_source: str, allow_emulated: bool, files: dict) -> None:
    """Refuse an emulated calibration for a real camera.

    Parameters
    ----------
    frame_source : str
        The estimator's ``source`` (``topic``, ``device``, ``video``, ``images``).
    allow_emulated : bool
        ``allow_emulated_calibration``: the camera is the rendered one.
    files : dict
        parameter name -> (path, meta) of each calibration file in use.
    """
    for param, (path, meta) in files.items():
        emulated = calibration_source(meta, f"{param} {path}") == EMULATED
        if emulated and frame_source in ("device", "topic") and not allow_emulated:
            raise ProvenanceError(
                f"parameter {param}: {path} is the emulated camera's calibration (meta.source: emulated), "
                f"not this camera's (source {frame_source}); make this camera's with {MAKES[param]}, "
                f"or set allow_emulated_calibration:=true if the frames are rendered")


def check_tags_match(meta: dict, tag_ids, tag_size: float, calibration_file, tags_file) -> None:
    """The tag ids and tag size (m) a tag calibration was measured with must be the tag map's.

    Raises ProvenanceError naming both files and both values (also when the calibration does
    not record them).
    """
    recorded_ids, recorded_size = meta.get("tag_ids"), meta.get("tag_size")
    if recorded_ids is None or recorded_size is None:
        raise ProvenanceError(f"tag calibration {calibration_file}: meta.tag_ids and meta.tag_size are not "
                              f"recorded; regenerate it with {MAKES['calibration_file']}")
    try:
        ids_match = [int(i) for i in recorded_ids] == [int(i) for i in tag_ids]
        size_match = math.isclose(float(recorded_size), float(tag_size), rel_tol=1e-6)
    except (TypeError, ValueError):
        raise ProvenanceError(f"tag calibration {calibration_file}: meta.tag_ids must be a list of integers "
                              f"and meta.tag_size a number (m), got {recorded_ids!r} and {recorded_size!r}") from None
    if not (ids_match and size_match):
        raise ProvenanceError(
            f"tag calibration {calibration_file} was measured with tags {list(recorded_ids)} of "
            f"{float(recorded_size) * 1e3:g} mm, the tag map {tags_file} has tags {list(tag_ids)} of "
            f"{float(tag_size) * 1e3:g} mm: recalibrate with {MAKES['calibration_file']}")
