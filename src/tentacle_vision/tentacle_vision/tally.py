"""What happened to the estimator's frames: counts for /diagnostics and a throttled log line.

Every frame that publishes nothing has a kind (:data:`KINDS`) and a reason in words. Each kind
is logged at most once per :data:`LOG_PERIOD_S` with its latest reason and how many frames of
that kind there were so far: a camera whose frames are all refused (the wrong size, an
unsupported encoding) says so in the log, not only on /diagnostics, and a steady stream of
them does not flood it.
"""
from __future__ import annotations

import math
import time

from .estimator import MISSING, Estimate

LOG_PERIOD_S = 5.0

#: kind of rejected frame -> its /diagnostics key. ``missing_tag`` and ``implausible`` are the
#: estimator's verdicts on a usable frame; the others make a frame unusable before estimation.
KINDS = {
    "missing_tag": "rejected_missing_tag",
    "implausible": "rejected_implausible",
    "oversize": "rejected_oversize",
    "size_mismatch": "rejected_size_mismatch",
    "bad_image": "rejected_bad_image",
    "no_camera_info": "rejected_no_camera_info",
}
UNUSABLE = ("oversize", "size_mismatch", "bad_image", "no_camera_info")


class Tally:
    """Counts of the frames (``frames``, ``published``, one per kind in ``rejected``) and the
    last reason; ``logger`` (an rclpy logger) gets the throttled warnings."""

    def __init__(self, logger=None, clock=time.monotonic, period: float = LOG_PERIOD_S):
        self.logger, self.clock, self.period = logger, clock, period
        self.frames = self.published = 0
        self.rejected = {kind: 0 for kind in KINDS}
        self.last_reason = ""
        self._logged = {kind: -math.inf for kind in KINDS}

    @property
    def unusable(self) -> int:
        return sum(self.rejected[k] for k in UNUSABLE)

    def count(self, est: Estimate) -> None:
        """One estimated frame: published, or rejected as the estimator says."""
        self.frames += 1
        if est.ok:
            self.published += 1
        else:
            self._reject("missing_tag" if est.failure == MISSING else "implausible", est.reason)

    def unusable_frame(self, kind: str, reason: str) -> None:
        """One frame that could not be estimated at all (``kind`` in :data:`UNUSABLE`)."""
        if kind not in UNUSABLE:
            raise ValueError(f"kind: must be one of {UNUSABLE}, got {kind!r}")
        self.frames += 1
        self._reject(kind, reason)

    def _reject(self, kind: str, reason: str) -> None:
        self.rejected[kind] += 1
        self.last_reason = reason
        now = self.clock()
        if self.logger is not None and now - self._logged[kind] >= self.period:
            self._logged[kind] = now
            self.logger.warning(f"frame rejected ({kind}): {reason} ({self.rejected[kind]} such frame(s) so far)")

    def values(self) -> list[tuple[str, int | str]]:
        """(key, value) pairs for /diagnostics."""
        return [("frames", self.frames), ("published", self.published),
                *((KINDS[k], n) for k, n in self.rejected.items()), ("unusable_frames", self.unusable),
                ("last_reason", self.last_reason)]
