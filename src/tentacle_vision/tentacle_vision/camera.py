"""Pinhole camera intrinsics and their ROS camera_info YAML form (no ROS import).

The YAML is the one camera_calibration_parsers reads and writes: ``image_width``,
``image_height``, ``camera_name``, ``camera_matrix`` / ``distortion_coefficients`` /
``rectification_matrix`` / ``projection_matrix`` as ``{rows, cols, data}`` and
``distortion_model`` (``plumb_bob``: k1 k2 p1 p2 k3, OpenCV's order).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import yaml

from tentacle_model.checks import check_number
from tentacle_model.yamlfile import read_yaml_mapping


class CameraError(ValueError):
    """Invalid intrinsics; the message names the field and the rule."""


@dataclasses.dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics of an unrectified monocular camera.

    Attributes:
        width, height: image size, px.
        camera_matrix: (3, 3) K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], px.
        distortion: (5,) plumb_bob coefficients k1, k2, p1, p2, k3 (dimensionless).
        name: camera_name of the YAML.
        meta: the YAML's ``meta`` mapping (where the calibration comes from:
            :mod:`tentacle_vision.provenance`); ROS camera_info readers ignore it.
    """

    width: int
    height: int
    camera_matrix: np.ndarray
    distortion: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(5))
    name: str = "camera"
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.meta, dict):
            raise CameraError(f"meta: must be a mapping, got {type(self.meta).__name__}")
        for field in ("width", "height"):
            check_number(f"image_{field}", getattr(self, field), int, positive=True, unit="px", error=CameraError)
        k = np.asarray(self.camera_matrix, dtype=np.float64)
        if k.shape != (3, 3) or not np.all(np.isfinite(k)):
            raise CameraError(f"camera_matrix: must be a finite 3x3 matrix, got shape {k.shape}")
        if k[0, 0] <= 0 or k[1, 1] <= 0 or k[2, 2] != 1 or k[1, 0] or k[2, 0] or k[2, 1]:
            raise CameraError("camera_matrix: must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
                              f"with fx, fy > 0, got {k.tolist()}")
        d = np.asarray(self.distortion, dtype=np.float64).reshape(-1)
        if d.size not in (4, 5, 8) or not np.all(np.isfinite(d)):
            raise CameraError(f"distortion: must be 4, 5 or 8 finite plumb_bob/rational coefficients, "
                              f"got {d.tolist()}")
        k.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "distortion", d)

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in px, OpenCV's order."""
        return (self.width, self.height)

    @property
    def projection_matrix(self) -> np.ndarray:
        """(3, 4) P = [K | 0] of a monocular, unrectified camera."""
        return np.hstack([self.camera_matrix, np.zeros((3, 1))])

    @property
    def distortion_model(self) -> str:
        return "rational_polynomial" if self.distortion.size == 8 else "plumb_bob"

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.distortion != 0))

    def to_dict(self) -> dict:
        def mat(a):
            a = np.atleast_2d(a)
            return {"rows": int(a.shape[0]), "cols": int(a.shape[1]),
                    "data": [float(x) for x in a.reshape(-1)]}

        out = {
            "image_width": int(self.width),
            "image_height": int(self.height),
            "camera_name": self.name,
            "camera_matrix": mat(self.camera_matrix),
            "distortion_model": self.distortion_model,
            "distortion_coefficients": mat(self.distortion[None, :]),
            "rectification_matrix": mat(np.eye(3)),
            "projection_matrix": mat(self.projection_matrix),
        }
        if self.meta:
            out["meta"] = self.meta
        return out

    @classmethod
    def from_dict(cls, data: dict, source: str = "camera_info") -> "CameraModel":
        if not isinstance(data, dict):
            raise CameraError(f"{source}: expected a camera_info mapping, got {type(data).__name__}")
        for key in ("image_width", "image_height", "camera_matrix", "distortion_coefficients"):
            if key not in data:
                raise CameraError(f"{source}: missing field {key}")

        def matrix(key, rows, cols=None):
            m = data[key]
            if not isinstance(m, dict) or "data" not in m:
                raise CameraError(f"{source}: {key} must be {{rows, cols, data}}")
            values = np.asarray(m["data"], dtype=np.float64)
            if cols is not None and values.size != rows * cols:
                raise CameraError(f"{source}: {key}.data must have {rows * cols} values, got {values.size}")
            return values.reshape(rows, -1) if cols is not None else values

        model = data.get("distortion_model", "plumb_bob")
        if model not in ("plumb_bob", "rational_polynomial"):
            raise CameraError(f"{source}: distortion_model must be plumb_bob or rational_polynomial, "
                              f"got {model!r}")
        try:
            return cls(width=data["image_width"], height=data["image_height"],
                       camera_matrix=matrix("camera_matrix", 3, 3),
                       distortion=matrix("distortion_coefficients", 1),
                       name=str(data.get("camera_name", "camera")), meta=data.get("meta") or {})
        except CameraError as exc:
            if str(exc).startswith(f"{source}: "):
                raise
            raise CameraError(f"{source}: {exc}") from None
        except (TypeError, ValueError) as exc:  # data that are not numbers
            raise CameraError(f"{source}: camera_matrix and distortion_coefficients data must be "
                              f"numbers ({exc})") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> "CameraModel":
        path = Path(path)
        data = read_yaml_mapping(path, "camera_info file", CameraError)
        return cls.from_dict(data, source=str(path))

    def to_yaml(self, path: str | Path, comment: str = "") -> None:
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)
        header = "".join(f"# {line}\n" for line in comment.splitlines())
        Path(path).write_text(header + text)

    @classmethod
    def from_camera_info(cls, width, height, k, d, name="camera") -> "CameraModel":
        """From the fields of a sensor_msgs/CameraInfo (K row-major, 9 values; D)."""
        return cls(width=int(width), height=int(height), camera_matrix=np.asarray(k, float).reshape(3, 3),
                   distortion=np.asarray(d, float) if len(d) else np.zeros(5), name=name)

    def undistort_normalized(self, pixels: np.ndarray) -> np.ndarray:
        """(K, 2) px -> (K, 2) ideal normalised image coordinates (x/z, y/z)."""
        import cv2

        pts = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.undistortPoints(pts, self.camera_matrix, self.distortion).reshape(-1, 2)
