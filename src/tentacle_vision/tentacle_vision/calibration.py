"""Calibration (pure): camera intrinsics from a ChArUco board; tag offsets, table plane and
base frame from one capture of the chain held straight."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from tentacle_model.checks import check_number
from tentacle_model.yamlfile import read_yaml_mapping

from . import geometry as g
from .camera import CameraModel
from .detector import TagDetector
from .layout import LayoutError, TagCalibration, TagLayout


class CalibrationError(RuntimeError):
    """The captures cannot give a calibration; the message says what was missing."""


# -- intrinsics ------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: squares_x x squares_y squares of square_length (m), markers of
    marker_length (m) from dictionary."""

    squares_x: int = 7
    squares_y: int = 5
    square_length: float = 0.04
    marker_length: float = 0.03
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self):
        for f in ("squares_x", "squares_y"):
            check_number(f"board.{f}", getattr(self, f), int, minimum=3, error=LayoutError)
        if not 0 < self.marker_length < self.square_length:
            raise LayoutError(f"board.marker_length: must be in (0, square_length = {self.square_length}), "
                              f"got {self.marker_length!r}")
        if not hasattr(cv2.aruco, self.dictionary):
            raise LayoutError(f"board.dictionary: {self.dictionary!r} is not an OpenCV ArUco dictionary")

    @classmethod
    def from_yaml(cls, path: str | Path) -> "BoardSpec":
        d = read_yaml_mapping(path, "board", LayoutError)
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise LayoutError(f"board {path}: unknown fields {sorted(unknown)}")
        return cls(**d)

    def board(self):
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length,
                                      self.marker_length, dictionary)


@dataclasses.dataclass
class IntrinsicsResult:
    camera: CameraModel
    rms_px: float       # RMS reprojection error over all views
    views_used: int
    corners_used: int


def calibrate_intrinsics(images, spec: BoardSpec, name: str = "camera", fix_k3: bool = True,
                         min_corners: int = 8) -> IntrinsicsResult:
    """Intrinsics K and plumb_bob distortion from views of a ChArUco board.

    Args:
        images: iterable of grey or BGR frames of one camera (same size).
        spec: the board.
        fix_k3: keep k3 = 0 (it is poorly determined by a handful of views).
        min_corners: views with fewer interpolated ChArUco corners are skipped.
    """
    board = spec.board()
    detector = cv2.aruco.CharucoDetector(board)
    obj, img, size = [], [], None
    for frame in images:
        gray = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            raise CalibrationError(f"images: all must have one size, got {size} and {gray.shape[::-1]}")
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < min_corners:
            continue
        o, i = board.matchImagePoints(corners, ids)
        obj.append(o.astype(np.float32))
        img.append(i.astype(np.float32))
    if len(obj) < 4:
        raise CalibrationError(f"images: need at least 4 views with {min_corners}+ ChArUco corners, "
                               f"found {len(obj)}")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, k, d, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    camera = CameraModel(int(size[0]), int(size[1]), k, d.reshape(-1)[:5], name=name)
    return IntrinsicsResult(camera, float(rms), len(obj), int(sum(len(o) for o in obj)))


# -- tags from one straight capture ----------------------------------------------------
@dataclasses.dataclass
class TagCalibrationResult:
    calibration: TagCalibration
    rms_px: float                 # reprojection RMS of the joint fit over all tag corners
    straightness: float           # largest distance of a link tag centre from the chain's line, m


def _pose3(pose) -> np.ndarray:
    """Planar pose -> (4, 4) on the plane z = 0."""
    return g.rigid(g.rot_z(pose[2]), [pose[0], pose[1], 0.0])


def calibrate_tags(images, camera: CameraModel, layout: TagLayout, link_lengths,
                   max_straightness: float = 0.003, detector: TagDetector | None = None) -> TagCalibrationResult:
    """Table plane, base frame, joint offsets and link frames from the straight chain.

    ``images`` is one frame or a list of frames of the same, still, straight chain (more
    frames average the corner noise down).

    The plane and every tag's planar pose are fitted together to all detected corners
    (least squares on the reprojection error, tags constrained to be squares of the
    configured size on one plane): better conditioned than any single tag's own pose.
    The base frame is the base tag's pose composed with its configured mounting, turned
    to the direction of the straight chain (the line through the link tags' centres).

    Raises:
        CalibrationError: a tag is missing, or the link tags do not lie on a line (the
            chain was not straight) within ``max_straightness`` (m).
    """
    detector = detector or TagDetector(layout.aruco_dictionary())
    frames = [images] if isinstance(images, np.ndarray) else list(images)
    if not frames:
        raise CalibrationError("images: need at least one frame")
    seen = []
    for k, image in enumerate(frames):
        corners, duplicates, _ = detector.detect(image)
        missing = [i for i in layout.ids if i not in corners or i in duplicates]
        if missing:
            raise CalibrationError(f"image {k}: tags {missing} not seen exactly once (need {list(layout.ids)})")
        seen.append(np.vstack([corners[i] for i in layout.ids]))
    lengths = np.asarray(link_lengths, dtype=np.float64)
    k, dist = camera.camera_matrix, camera.distortion
    model = g.tag_corners(layout.tag_size)

    # nominal straight layout in the base frame, for the starting point
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    nominal = [layout.base_tag_pose] + [g.compose((starts[j], 0, 0), layout.link_tag_poses[j])
                                        for j in range(layout.num_links)]
    obj = np.vstack([np.hstack([g.apply(p, model), np.zeros((4, 1))]) for p in nominal])
    pix = np.mean(seen, axis=0)  # the chain is still: average the frames' corners
    ok, rvec, tvec = cv2.solvePnP(obj, pix, k, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("image: solvePnP found no pose of the tag plane")

    # joint fit: plane pose (6) + planar pose of every tag but the base tag (gauge: the
    # plane frame is the base tag's frame)
    rel = [g.compose(g.inverse(nominal[0]), p) for p in nominal[1:]]
    cam_from_tag0 = g.rigid(cv2.Rodrigues(rvec)[0], tvec.reshape(3)) @ _pose3(nominal[0])
    x0 = np.concatenate([cv2.Rodrigues(cam_from_tag0[:3, :3])[0].ravel(), cam_from_tag0[:3, 3],
                         np.concatenate(rel)])

    def project(x):
        poses = [np.zeros(3)] + [x[6 + 3 * j: 9 + 3 * j] for j in range(layout.num_links)]
        pts = np.vstack([np.hstack([g.apply(p, model), np.zeros((4, 1))]) for p in poses])
        uv, _ = cv2.projectPoints(pts, x[:3], x[3:6], k, dist)
        return uv.reshape(-1, 2)

    fit = least_squares(lambda x: (project(x) - pix).ravel(), x0, method="lm")
    rms = float(np.sqrt(np.mean(np.sum((project(fit.x) - pix) ** 2, 1))))
    cam_from_tag0 = g.rigid(cv2.Rodrigues(fit.x[:3])[0], fit.x[3:6])
    tags = [np.zeros(3)] + [fit.x[6 + 3 * j: 9 + 3 * j] for j in range(layout.num_links)]  # in tag 0's frame

    # base frame: base tag ∘ configured mounting, heading along the straight chain
    b0 = g.inverse(layout.base_tag_pose)
    centres = np.array([t[:2] for t in tags[1:]])
    if layout.num_links >= 2:
        c = centres - centres.mean(0)
        direction = np.linalg.svd(c)[2][0]
        if direction @ (centres[-1] - centres[0]) < 0:
            direction = -direction
        normal = np.array([-direction[1], direction[0]])
        straightness = float(np.max(np.abs(c @ normal)))
    else:
        direction = centres[0] - b0[:2]
        straightness = 0.0
    if straightness > max_straightness:
        raise CalibrationError(f"image: the link tags lie up to {straightness * 1e3:.1f} mm off one line "
                               f"(limit {max_straightness * 1e3:.1f} mm): hold the chain straight")
    base = np.array([b0[0], b0[1], np.arctan2(direction[1], direction[0])])
    to_base = g.inverse(base)
    tags_base = [g.compose(to_base, t) for t in tags]

    offsets = g.wrap(np.diff([0.0] + [t[2] for t in tags_base[1:]]))
    link_in_tag = np.array([g.compose(g.inverse(tags_base[j + 1]), (starts[j], 0, 0))
                            for j in range(layout.num_links)])
    ee = g.apply(g.inverse(tags_base[-1]), [[lengths.sum(), 0.0]])[0]
    cal = TagCalibration(camera_from_plane=cam_from_tag0 @ _pose3(base),
                         base_in_base_tag=base, joint_offsets=offsets, link_in_tag=link_in_tag,
                         end_effector_in_tag=ee,
                         meta={"reprojection_rms_px": rms, "straightness_m": straightness,
                               "tag_ids": list(layout.ids), "tag_size": layout.tag_size})
    return TagCalibrationResult(cal, rms, straightness)


def nominal_calibration(layout: TagLayout, link_lengths, camera_from_base: np.ndarray) -> TagCalibration:
    """The calibration of perfectly mounted tags seen from a known camera pose (what
    :func:`calibrate_tags` should find on such a rig; used by tests and the benchmark)."""
    lengths = np.asarray(link_lengths, dtype=np.float64)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    mounts = layout.link_tag_poses
    tags0 = [g.compose((starts[j], 0, 0), mounts[j]) for j in range(layout.num_links)]
    return TagCalibration(
        camera_from_plane=camera_from_base, base_in_base_tag=g.inverse(layout.base_tag_pose),
        joint_offsets=g.wrap(np.diff([0.0] + [t[2] for t in tags0])),
        link_in_tag=np.array([g.inverse(m) for m in mounts]),
        end_effector_in_tag=g.apply(g.inverse(tags0[-1]), [[lengths.sum(), 0.0]])[0])
