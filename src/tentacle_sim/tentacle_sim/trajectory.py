"""Joint trajectories as CSV: a header ``t,joint_1,...,joint_N`` then rows (s, rad...)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


class TrajectoryError(ValueError):
    pass


def load_trajectory(path: str | Path, num_joints: int | None = None):
    """(times (T,) s, joint_angles (T, N) rad) from a CSV; times must increase."""
    path = Path(path)
    try:
        lines = [l for l in path.read_text(encoding="utf-8").splitlines() if l.strip() and not l.startswith("#")]
    except OSError as exc:
        raise TrajectoryError(f"trajectory {path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise TrajectoryError(f"trajectory {path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    header = [h.strip() for h in lines[0].split(",")] if lines else []
    if not header or header[0] != "t" or header[1:] != [f"joint_{j + 1}" for j in range(len(header) - 1)] \
            or len(header) < 2:
        raise TrajectoryError(f"trajectory {path}: header must be t,joint_1,...,joint_N, got {lines[:1]}")
    try:
        data = np.array([[float(v) for v in l.split(",")] for l in lines[1:]], dtype=np.float64)
    except ValueError as exc:
        raise TrajectoryError(f"trajectory {path}: every value must be a number ({exc})") from exc
    if data.ndim != 2 or data.shape[0] < 1 or data.shape[1] != len(header):
        raise TrajectoryError(f"trajectory {path}: need at least one row of {len(header)} values")
    if not np.all(np.isfinite(data)):
        raise TrajectoryError(f"trajectory {path}: every value must be finite")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise TrajectoryError(f"trajectory {path}: t must increase")
    if num_joints is not None and data.shape[1] - 1 != num_joints:
        raise TrajectoryError(f"trajectory {path}: has {data.shape[1] - 1} joints, the design {num_joints}")
    return data[:, 0], data[:, 1:]


def save_trajectory(path: str | Path, times, joint_angles) -> None:
    angles = np.atleast_2d(joint_angles)
    header = "t," + ",".join(f"joint_{j + 1}" for j in range(angles.shape[1]))
    rows = [",".join(repr(float(v)) for v in (t, *a)) for t, a in zip(times, angles)]
    Path(path).write_text("\n".join([header, *rows]) + "\n")
