"""The excitation sequence: winch commands that show a design's whole workspace to a camera.

Pure (numpy and tentacle_model). Identification (:mod:`tentacle_policy.identify`) fits the
build's parameters to what the rig does at known winch angles θ_A, so the commands must
(1) reach every regime of the transmission: each tendon alone taut (its row of R^F and R^A,
and l_pre through the joints it leaves at rest), both taut together, and near the stops; and
(2) visit each command from both directions (all but the serpentine's turns and the top of
each sweep, which are approached winding both times), so the report can measure hysteresis
(capstan and joint friction make the winding and unwinding branches differ) instead of
fitting it.

The sequence, with s_i the winch's saturation angle (R^F θ_hi)_i / R^A_i (beyond it the chain
is at its stops and a command changes nothing) and the levels f = 0, 1/L, ..., 1 of
``fraction`` × s_i (default L = 6, fraction 0.9):

1. winch 1 alone up the levels and back down to 0, then winch 2 alone, ... (one-tendon
   branches, both directions);
2. a serpentine over the grid of both winches' levels (winch 1 outer, winch 2 inner,
   alternating direction), then the same grid in reverse order back to the start (every
   two-tendon point from both sides);
3. θ_A = 0 at the end (the start state).

A step holds its command until the policy node's settle rule says the chain has settled,
exactly as a policy's step does. With M = 2 and L = 6 that is 2 × 12 + 2 × 49 + 1 = 123 steps,
about 2 min on the emulated rig.
"""
from __future__ import annotations

import hashlib
import itertools

import numpy as np

from tentacle_model import TendonDesign
from tentacle_model.checks import check_number

EXCITATION_NAME = "excitation"


def saturation_angles(design: TendonDesign) -> np.ndarray:
    """(M,) s_i = (R^F θ_hi)_i / R^A_i, rad, capped by the upper winch limit: the largest
    winch angle that still moves the chain."""
    s = design.flexion_radii @ design.joint_limits[:, 1] / design.winch_radii
    return np.minimum(s, design.winch_limits[:, 1])


def excitation_plan(design: TendonDesign, levels: int = 6, fraction: float = 0.9) -> np.ndarray:
    """(K, M) winch commands θ_A, rad, of the excitation sequence (module docstring).

    Raises ValueError (naming the argument) for ``levels`` < 1 or ``fraction`` outside (0, 1].
    """
    levels = check_number("levels", levels, int, minimum=1)
    fraction = check_number("fraction", fraction, positive=True, maximum=1.0)
    m = design.num_winches
    top = fraction * saturation_angles(design)
    f = np.linspace(0.0, 1.0, levels + 1)
    steps = []
    for i in range(m):  # 1. one tendon at a time, up then down
        for v in np.concatenate([f[1:], f[-2::-1]]):
            a = np.zeros(m)
            a[i] = v * top[i]
            steps.append(a)
    # 2. serpentine over all winches' levels (the last winch fastest)
    grid = np.array(list(itertools.product(range(levels + 1), repeat=m)))
    # serpentine: reverse the fastest index on every other row, so consecutive points are neighbours
    if m >= 2:
        rows = grid[:, :-1]
        row_id = np.ravel_multi_index(rows.T, (levels + 1,) * (m - 1)) if m > 2 else rows[:, 0]
        flip = row_id % 2 == 1
        grid[flip, -1] = levels - grid[flip, -1]
    points = grid / levels * top
    steps += list(points) + list(points[::-1])
    steps.append(np.zeros(m))  # 3. back to the start state
    return np.clip(np.array(steps), design.winch_limits[:, 0], design.winch_limits[:, 1])


def excitation_id(plan: np.ndarray) -> str:
    """``"excitation@<12 hex>"``: the sequence's identity in the bag (the policy_id field of
    its episode events), a digest of its float64 commands."""
    digest = hashlib.sha256(np.ascontiguousarray(plan, dtype=np.float64).tobytes()).hexdigest()[:12]
    return f"{EXCITATION_NAME}@{digest}"
