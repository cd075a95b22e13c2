"""Joint angles θ_J and the end effector from the tags seen in one frame (pure, no ROS).

Method (why the plane and not each tag's own pose): the rig's tags lie on the table
plane, whose pose in the camera is calibrated once (:mod:`tentacle_vision.calibration`)
from all tags of a straight capture together. Each frame, a tag's 4 sub-pixel corners
are undistorted, back-projected onto that plane (its homography) and fitted with a
square: 8 measurements for the 3 planar unknowns (x, y, yaw). A per-tag solvePnP
instead fits 6 unknowns to the same 8 numbers; on a tag some 30 px wide its tilt is
poorly determined (IPPE's two-fold ambiguity) and the tilt error leaks into the yaw.
``bench/bench_vision.py`` measures both: the plane fit is the more accurate, if only by a
little (median joint error 0.00048 vs 0.00065 rad on the rendered frames). The
IPPE_SQUARE poses are still computed, as a plausibility check (a tag whose best pose is
tilted off the plane is not lying on it).

θ_j = yaw_j - yaw_{j-1} - offset_j (yaw_0: the base frame's heading, from the base tag),
unwrapped continuously against the last accepted frame. A frame where a needed tag is
missing, or a check of :class:`tentacle_vision.layout.Checks` fails, gives no angles.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import geometry as g
from .camera import CameraModel
from .detector import TagDetector
from .layout import TagCalibration, TagLayout

MISSING = "missing"
IMPLAUSIBLE = "implausible"


@dataclasses.dataclass
class Estimate:
    """The result of one frame.

    Attributes:
        ok: True when joint_angles and end_effector are valid.
        failure: None, ``"missing"`` or ``"implausible"``.
        reason: what failed, for diagnostics (empty when ok).
        joint_angles: (N,) θ_J, rad (None unless ok).
        end_effector: (2,) tip of link N in the base frame, m (None unless ok).
        corners: id -> (4, 2) detected pixel corners (for the debug image).
        tag_poses: id -> (3,) planar pose of each evaluated tag in the base frame.
    """

    ok: bool
    failure: str | None = None
    reason: str = ""
    joint_angles: np.ndarray | None = None
    end_effector: np.ndarray | None = None
    corners: dict = dataclasses.field(default_factory=dict)
    tag_poses: dict = dataclasses.field(default_factory=dict)


class JointEstimator:
    """Frames in, joint angles out; keeps the unwrapping state between frames.

    Args:
        camera: intrinsics of the frames.
        layout: the tag map (dictionary, size, ids, checks).
        calibration: the measured table plane, base frame, offsets and link frames.
        link_lengths: (N,) L, m (from the design).
        joint_limits: (N, 2) mechanical stops, rad (from the design).
        corner_refinement: ArUco corner refinement (``subpix`` by default).
    """

    def __init__(self, camera: CameraModel, layout: TagLayout, calibration: TagCalibration,
                 link_lengths, joint_limits, corner_refinement: str = "subpix"):
        n = layout.num_links
        self.link_lengths = np.asarray(link_lengths, dtype=np.float64)
        self.joint_limits = np.asarray(joint_limits, dtype=np.float64)
        if self.link_lengths.shape != (n,):
            raise ValueError(f"link_lengths: the tag map has {n} link tags, the design {self.link_lengths.size} links")
        if calibration.joint_offsets.size != n:
            raise ValueError(f"calibration: has {calibration.joint_offsets.size} joint offsets, the tag map {n} links")
        self.camera, self.layout, self.calibration = camera, layout, calibration
        self.detector = TagDetector(layout.aruco_dictionary(), corner_refinement)
        self.plane_normal = calibration.camera_from_plane[:3, 2]
        self.previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the unwrapping history (a new, unrelated sequence)."""
        self.previous = None

    def estimate(self, image: np.ndarray) -> Estimate:
        corners, duplicates, quality = self.detector.detect(image)
        return self.estimate_from_corners(corners, duplicates, quality)

    def _planar_tag(self, tag_id: int, corners_px: np.ndarray):
        """(pose in the plane frame, None) or (None, reason)."""
        lay, checks = self.layout, self.layout.checks
        pts = g.plane_points(self.camera.undistort_normalized(corners_px), self.calibration.camera_from_plane)
        if not np.all(np.isfinite(pts)):
            return None, f"tag {tag_id}: corners do not meet the table plane"
        pose, rms, scale = g.fit_square(pts, lay.tag_size)
        if rms > checks.max_fit_residual:
            return None, f"tag {tag_id}: not a square on the table (fit residual {rms * 1e3:.2f} mm)"
        if abs(scale - 1) > checks.max_scale_error:
            return None, f"tag {tag_id}: apparent size {scale * lay.tag_size * 1e3:.1f} mm, configured " \
                         f"{lay.tag_size * 1e3:.1f} mm (off the table plane?)"
        tilt = g.tag_tilt(corners_px, lay.tag_size, self.camera.camera_matrix, self.camera.distortion,
                          self.plane_normal)
        if tilt > checks.max_tilt:
            return None, f"tag {tag_id}: tilted {tilt:.2f} rad from the table plane"
        return pose, None

    def estimate_from_corners(self, corners: dict, duplicates=(), quality: dict | None = None) -> Estimate:
        """Joint angles from detected corners (id -> (4, 2) px) and, when known, each
        tag's (edge_rms px, contrast) (see :class:`TagDetector`)."""
        lay, cal = self.layout, self.calibration
        out = Estimate(ok=False, corners=corners)
        for j, tag_id in enumerate(lay.ids):
            if tag_id in duplicates:
                out.failure, out.reason = IMPLAUSIBLE, f"tag {tag_id} seen more than once"
                return out
            if tag_id not in corners:
                what = "base" if j == 0 else f"link {j}"
                out.failure, out.reason = MISSING, f"tag {tag_id} ({what}) not seen"
                return out
        for tag_id in lay.ids:
            rms, contrast = (quality or {}).get(tag_id, (float("nan"), float("nan")))
            if rms > lay.checks.max_edge_rms:  # NaN (not measured) passes
                out.failure = IMPLAUSIBLE
                out.reason = f"tag {tag_id}: edges not straight ({rms:.2f} px off a line; partly covered?)" \
                    if np.isfinite(rms) else f"tag {tag_id}: an edge could not be traced (partly covered?)"
                return out
            if contrast < lay.checks.min_contrast:
                out.failure = IMPLAUSIBLE
                out.reason = f"tag {tag_id}: its cells do not show the marker cleanly (contrast {contrast:.2f}; " \
                             "partly covered?)"
                return out
        planar = []
        for tag_id in lay.ids:
            pose, why = self._planar_tag(tag_id, corners[tag_id])
            if why:
                out.failure, out.reason = IMPLAUSIBLE, why
                return out
            planar.append(pose)

        base = g.compose(planar[0], cal.base_in_base_tag)
        to_base = g.inverse(base)
        out.tag_poses = {i: g.compose(to_base, p) for i, p in zip(lay.ids, planar)}
        yaws = np.array([base[2]] + [p[2] for p in planar[1:]])
        raw = g.wrap(np.diff(yaws) - cal.joint_offsets)
        theta = raw if self.previous is None else self.previous + g.wrap(raw - self.previous)

        margin = lay.checks.joint_limit_margin
        lo, hi = self.joint_limits[:, 0] - margin, self.joint_limits[:, 1] + margin
        bad = np.flatnonzero((theta < lo) | (theta > hi))
        if bad.size:
            j = int(bad[0])
            out.failure, out.reason = IMPLAUSIBLE, f"joint_{j + 1} = {theta[j]:.3f} rad is beyond its limits"
            return out

        # chain consistency: joint j seen from link j's tag must meet the tip of link j - 1
        tip = np.zeros(3)  # joint 1 is the base frame's origin
        for j in range(lay.num_links):
            link = g.compose(out.tag_poses[lay.link_tag_ids[j]], cal.link_in_tag[j])
            gap = float(np.hypot(*(link[:2] - tip[:2])))
            if gap > lay.checks.max_joint_gap:
                out.failure, out.reason = IMPLAUSIBLE, \
                    f"tag {lay.link_tag_ids[j]} (link {j + 1}) is {gap * 1e3:.1f} mm from where link {j} ends"
                return out
            tip = g.compose(link, (self.link_lengths[j], 0.0, 0.0))

        last = out.tag_poses[lay.link_tag_ids[-1]]
        tip = g.apply(last, cal.end_effector_in_tag)[0]
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(tip))):
            # NaN passes every comparison above; it must not reach a topic nor the unwrapping
            out.failure, out.reason = IMPLAUSIBLE, "joint angles or end effector not finite"
            return out
        out.end_effector = tip
        out.joint_angles = theta
        out.ok = True
        self.previous = theta
        return out


def estimator_from_files(camera: CameraModel, tags_file, calibration_file, design_file, **kw) -> JointEstimator:
    """A :class:`JointEstimator` from the rig's config files (link lengths and joint limits
    from the design). The tag calibration must have been measured with the tag map's ids and
    tag size (:func:`tentacle_vision.provenance.check_tags_match`)."""
    from .provenance import check_tags_match
    from .yamlio import read_design

    design = read_design(design_file)
    layout, calibration = TagLayout.from_yaml(tags_file), TagCalibration.from_yaml(calibration_file)
    check_tags_match(calibration.meta, layout.ids, layout.tag_size, calibration_file, tags_file)
    return JointEstimator(camera, layout, calibration, design.link_lengths, design.joint_limits, **kw)
