"""Where the tags are: the tag map (dictionary, size, ids, mounting) and its calibration.

Frames (all planar poses are ``(x, y, yaw)`` in m, m, rad):

* ``base``: the contract's frame at joint 1, x along the straight chain, y left, z up to
  the camera. Its z = 0 plane is taken to be the plane of the tag faces.
* link j's frame: origin at joint j, x along link j (towards joint j + 1).
* a tag's frame: origin at the centre of its black square, x to the right and y up in
  the marker image (OpenCV's marker convention), z out of the face.

The tag map says where each tag is meant to be mounted (used by the renderer and as the
nominal values); the calibration (:class:`TagCalibration`) says where it really is, as
measured from one capture of the chain held straight.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import yaml

from tentacle_model.checks import check_number, number_fits, number_rule
from tentacle_model.yamlfile import read_yaml_mapping


class LayoutError(ValueError):
    """Invalid tag map or calibration; the message names the field and the rule."""


def _pose(value, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise LayoutError(f"{field}: must be [x, y, yaw] (m, m, rad), got {value!r}") from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise LayoutError(f"{field}: must be 3 finite numbers [x, y, yaw] (m, m, rad), got {value!r}")
    return arr


def _dictionary_size(name: str) -> int:
    import cv2

    if not hasattr(cv2.aruco, name) or not name.startswith("DICT_"):
        raise LayoutError(f"dictionary: {name!r} is not an OpenCV ArUco dictionary (e.g. DICT_APRILTAG_36h11)")
    return len(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList)


@dataclasses.dataclass(frozen=True)
class Checks:
    """Plausibility tolerances: a frame failing one publishes no joint state.

    Attributes:
        max_tilt: largest angle between a tag's normal (solvePnP IPPE_SQUARE, the better
            of its two solutions) and the table plane's normal, rad.
        max_fit_residual: largest RMS distance of a tag's corners, back-projected onto
            the table plane, from the best-fitting square of the configured size, m.
        max_scale_error: largest relative difference between the fitted and the
            configured tag size (a tag off the plane looks bigger or smaller).
        max_joint_gap: largest distance between joint j as seen from link j's tag and as
            the tip of link j - 1 (seen from its tag, or the base), m.
        joint_limit_margin: angles beyond the design's joint limits by more than this are
            rejected, rad.
        max_edge_rms: largest RMS distance of a tag's edge points from the straight line
            fitted to its edge, px (the worst of its 4 edges): a partly covered tag has a
            bent or broken edge.
        min_contrast: smallest contrast of a tag's cells and quiet zone against its
            marker (see tentacle_vision.detector.marker_contrast; 0.4-0.7 when clean).
    """

    max_tilt: float = 0.5
    max_fit_residual: float = 0.0015
    max_scale_error: float = 0.08
    max_joint_gap: float = 0.012
    joint_limit_margin: float = 0.15
    max_edge_rms: float = 0.15
    min_contrast: float = 0.2

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check_number(f"checks.{f.name}", getattr(self, f.name), positive=True, error=LayoutError)


@dataclasses.dataclass(frozen=True, eq=False)
class TagLayout:
    """The tag map.

    Attributes:
        dictionary: OpenCV predefined dictionary name, e.g. ``DICT_APRILTAG_36h11``.
        tag_size: side of a tag's black square, m.
        base_tag_id: id of the tag fixed to the base.
        base_tag_pose: (3,) where the base tag is mounted, in the base frame.
        link_tag_ids: (N,) id of link j's tag.
        link_tag_poses: (N, 3) where link j's tag is mounted, in link j's frame.
        checks: plausibility tolerances.
    """

    dictionary: str
    tag_size: float
    base_tag_id: int
    base_tag_pose: np.ndarray
    link_tag_ids: tuple[int, ...]
    link_tag_poses: np.ndarray
    checks: Checks = Checks()

    def __post_init__(self):
        size = _dictionary_size(self.dictionary)
        check_number("tag_size", self.tag_size, positive=True, unit="m", error=LayoutError)
        ids = (self.base_tag_id, *self.link_tag_ids)
        for i in ids:
            # not check_number: the message names the dictionary the bound comes from
            if not number_fits(i, int, minimum=0, maximum=size - 1):
                raise LayoutError(f"tag ids: each must be {number_rule(int, minimum=0, maximum=size - 1)} "
                                  f"for {self.dictionary}, got {i!r}")
        if len(set(ids)) != len(ids):
            raise LayoutError(f"tag ids: must be distinct, got base {self.base_tag_id} and links {list(self.link_tag_ids)}")
        if not self.link_tag_ids:
            raise LayoutError("link_tags: need one tag per link, got none")
        poses = np.asarray(self.link_tag_poses, dtype=np.float64)
        if poses.shape != (len(self.link_tag_ids), 3):
            raise LayoutError(f"link_tags: each needs a pose [x, y, yaw]; got shape {poses.shape}")
        object.__setattr__(self, "base_tag_pose", _pose(self.base_tag_pose, "base_tag.pose"))
        object.__setattr__(self, "link_tag_poses", poses)
        object.__setattr__(self, "link_tag_ids", tuple(int(i) for i in self.link_tag_ids))

    @property
    def num_links(self) -> int:
        return len(self.link_tag_ids)

    @property
    def ids(self) -> tuple[int, ...]:
        """Base tag first, then link 1..N."""
        return (self.base_tag_id, *self.link_tag_ids)

    def aruco_dictionary(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    @classmethod
    def from_yaml(cls, path: str | Path) -> "TagLayout":
        path = Path(path)
        d = read_yaml_mapping(path, "tag map", LayoutError)
        for key in ("dictionary", "tag_size", "base_tag", "link_tags"):
            if key not in d:
                raise LayoutError(f"tag map {path}: missing field {key}")
        try:
            links = list(d["link_tags"])
            checks = Checks(**(d.get("checks") or {}))
            return cls(dictionary=str(d["dictionary"]), tag_size=d["tag_size"],
                       base_tag_id=d["base_tag"]["id"], base_tag_pose=d["base_tag"]["pose"],
                       link_tag_ids=tuple(t["id"] for t in links),
                       link_tag_poses=np.array([_pose(t["pose"], f"link_tags[{k}].pose")
                                                for k, t in enumerate(links)]).reshape(-1, 3),
                       checks=checks)
        except LayoutError as exc:
            raise LayoutError(f"tag map {path}: {exc}") from None
        except (KeyError, TypeError) as exc:
            raise LayoutError(f"tag map {path}: base_tag and each link_tags entry need id and pose "
                              f"({exc})") from exc


@dataclasses.dataclass(frozen=True, eq=False)
class TagCalibration:
    """Where the tags really are, from one capture of the straight chain.

    Attributes:
        camera_from_plane: (4, 4) pose of the table-plane frame in the camera's optical
            frame (x right, y down, z forward), m. Its z = 0 plane holds the tag faces.
        base_in_base_tag: (3,) the base frame in the base tag's frame.
        joint_offsets: (N,) measured relative yaw of consecutive tags at θ = 0, rad;
            θ_j = yaw_j - yaw_{j-1} - offset_j (yaw_0: the base frame's heading).
        link_in_tag: (N, 3) link j's frame in its tag's frame.
        end_effector_in_tag: (2,) the tip of link N in its tag's frame, m.
    """

    camera_from_plane: np.ndarray
    base_in_base_tag: np.ndarray
    joint_offsets: np.ndarray
    link_in_tag: np.ndarray
    end_effector_in_tag: np.ndarray
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        t = np.asarray(self.camera_from_plane, dtype=np.float64)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)) \
                or not np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-6) \
                or not np.allclose(t[3], [0, 0, 0, 1]):
            raise LayoutError("camera_from_plane: must be a 4x4 rigid transform (orthonormal rotation)")
        offsets = np.asarray(self.joint_offsets, dtype=np.float64).reshape(-1)
        links = np.asarray(self.link_in_tag, dtype=np.float64)
        if links.shape != (offsets.size, 3):
            raise LayoutError(f"link_in_tag: must be one [x, y, yaw] per joint ({offsets.size}), got {links.shape}")
        ee = np.asarray(self.end_effector_in_tag, dtype=np.float64)
        if ee.shape != (2,):
            raise LayoutError(f"end_effector_in_tag: must be [x, y] in m, got {ee.tolist()}")
        for name, a in (("joint_offsets", offsets), ("link_in_tag", links), ("end_effector_in_tag", ee)):
            if not np.all(np.isfinite(a)):
                raise LayoutError(f"{name}: every value must be finite")
        object.__setattr__(self, "camera_from_plane", t)
        object.__setattr__(self, "base_in_base_tag", _pose(self.base_in_base_tag, "base_in_base_tag"))
        object.__setattr__(self, "joint_offsets", offsets)
        object.__setattr__(self, "link_in_tag", links)
        object.__setattr__(self, "end_effector_in_tag", ee)

    def to_yaml(self, path: str | Path, comment: str = "") -> None:
        data = {
            "camera_from_plane": {"rotation": self.camera_from_plane[:3, :3].tolist(),
                                  "translation": self.camera_from_plane[:3, 3].tolist()},
            "base_in_base_tag": self.base_in_base_tag.tolist(),
            "joint_offsets": self.joint_offsets.tolist(),
            "link_in_tag": self.link_in_tag.tolist(),
            "end_effector_in_tag": self.end_effector_in_tag.tolist(),
            "meta": self.meta,
        }
        header = "".join(f"# {line}\n" for line in comment.splitlines())
        Path(path).write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))

    @classmethod
    def from_yaml(cls, path: str | Path) -> "TagCalibration":
        path = Path(path)
        d = read_yaml_mapping(path, "tag calibration", LayoutError)
        try:
            t = np.eye(4)
            t[:3, :3] = np.asarray(d["camera_from_plane"]["rotation"], dtype=np.float64)
            t[:3, 3] = np.asarray(d["camera_from_plane"]["translation"], dtype=np.float64)
            return cls(camera_from_plane=t, base_in_base_tag=d["base_in_base_tag"],
                       joint_offsets=d["joint_offsets"], link_in_tag=d["link_in_tag"],
                       end_effector_in_tag=d["end_effector_in_tag"], meta=d.get("meta") or {})
        except LayoutError as exc:
            raise LayoutError(f"tag calibration {path}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise LayoutError(f"tag calibration {path}: needs camera_from_plane {{rotation, translation}}, "
                              f"base_in_base_tag, joint_offsets, link_in_tag, end_effector_in_tag ({exc})") from exc
