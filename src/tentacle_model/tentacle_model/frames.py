"""The chain's coordinate frames as a transform tree (pure numpy, any batch shape).

Frames (REP 103: x forward, y left, z up, right-handed; m and rad; names after REP 105's
style, with the chain's own ``base`` as its root):

* ``base``: at joint 1, x along the straight chain, z up (see :mod:`tentacle_model.design`).
* ``link_j`` (j = 1..N): origin at joint j, x along link j, z up; turned by θ_j about z
  from link j - 1 (from ``base`` for j = 1).
* ``tip``: the end of link N, x = L_N in ``link_N``, same orientation as ``link_N``.

Each transform is the pose of the child frame in its parent's, as TF carries it (the
translation is where the child's origin lies in the parent frame). The tree is a single
chain: base -> link_1 -> ... -> link_N -> tip.
"""
from __future__ import annotations

import numpy as np

#: The chain's root frame, at joint 1: the frame of every message of the graph (one
#: definition; nodes import it from here).
BASE_FRAME = "base"
TIP_FRAME = "tip"
#: The overhead camera's optical frame (REP 103 optical convention: x right, y down, z
#: forward out of the lens), published by the joint estimator from its calibration.
CAMERA_OPTICAL_FRAME = "camera_optical_frame"


def link_frame(j: int) -> str:
    """Name of the frame of link j (1-based)."""
    return f"link_{j}"


def chain_frames(num_joints: int) -> tuple[list[str], list[str]]:
    """(parents, children) of the N + 1 transforms of an N-joint chain, in chain order."""
    links = [link_frame(j + 1) for j in range(num_joints)]
    return [BASE_FRAME, *links], [*links, TIP_FRAME]


def chain_transforms(joint_angles, link_lengths) -> tuple[np.ndarray, np.ndarray]:
    """Parent-to-child transforms of the chain's frames (see :func:`chain_frames`).

    Parameters
    ----------
    joint_angles : array_like, shape (..., N)
        θ_J, rad.
    link_lengths : array_like, shape (..., N)
        L, m (broadcast against ``joint_angles``).

    Returns
    -------
    translations : ndarray, shape (..., N + 1, 3)
        Child origin in the parent frame, m: row 0 (base -> link_1) is 0, row j
        (link_j -> link_{j+1}, or link_N -> tip for j = N) is (L_j, 0, 0).
    quaternions : ndarray, shape (..., N + 1, 4)
        Child orientation in the parent frame as (x, y, z, w), unit: row j < N turns by
        θ_{j+1} about z, row N (link_N -> tip) is the identity.

    Raises
    ------
    ValueError
        When the last axes of ``joint_angles`` and ``link_lengths`` differ.
    """
    theta = np.asarray(joint_angles, dtype=np.float64)
    lengths = np.asarray(link_lengths, dtype=np.float64)
    if theta.shape[-1:] != lengths.shape[-1:]:
        raise ValueError(f"link_lengths: last axis must match joint_angles ({theta.shape[-1:]}), "
                         f"got shape {lengths.shape}")
    theta, lengths = np.broadcast_arrays(theta, lengths)
    batch, n = theta.shape[:-1], theta.shape[-1]
    translations = np.zeros((*batch, n + 1, 3))
    translations[..., 1:, 0] = lengths
    angles = np.concatenate([theta, np.zeros((*batch, 1))], -1)  # the tip does not turn
    quaternions = np.zeros((*batch, n + 1, 4))
    quaternions[..., 2] = np.sin(angles / 2)
    quaternions[..., 3] = np.cos(angles / 2)
    return translations, quaternions


def inverse_transform(matrix) -> tuple[np.ndarray, np.ndarray]:
    """Translation (3,) m and quaternion (x, y, z, w) of the inverse of a rigid transform.

    Parameters
    ----------
    matrix : array_like, shape (4, 4)
        Pose of frame A in frame B (e.g. the calibration's ``camera_from_plane``: the
        base in the camera frame), rotation nearly orthonormal.

    Returns
    -------
    translation : ndarray, shape (3,)
        Origin of B in A, m.
    quaternion : ndarray, shape (4,)
        Orientation of B in A, (x, y, z, w), unit, w >= 0.
    """
    from scipy.spatial.transform import Rotation

    t = np.asarray(matrix, dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f"matrix: must be a 4x4 rigid transform, got shape {t.shape}")
    inverse = Rotation.from_matrix(t[:3, :3]).inv()  # from_matrix re-orthonormalises a calibration
    q = inverse.as_quat()
    return -inverse.apply(t[:3, 3]), q if q[3] >= 0 else -q
