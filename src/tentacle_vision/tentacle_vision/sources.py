"""Frame sources the estimator owns: a V4L2 camera (by path or index, with its size, pixel format
and rate checked), a video file or an image folder."""
from __future__ import annotations

import dataclasses
import glob
import os
import time
from pathlib import Path

import cv2
import numpy as np


class SourceError(RuntimeError):
    pass


class FrameSource:
    """``read()`` -> (frame BGR uint8 or None at the end, capture time in s since the epoch).

    The capture time of a live camera is its buffer's timestamp (or the grab time: see
    :func:`capture_stamp`), never the time after decoding or processing; a file
    has no capture time of its own, so it is the time the frame is read (the node paces
    playback at ``frame_rate``).
    ``unreadable``: input files skipped because they do not decode (``last_unreadable``: the
    latest of them); only an image folder has such files.
    """

    unreadable = 0
    last_unreadable = ""

    def read(self):
        raise NotImplementedError

    def close(self):
        pass


@dataclasses.dataclass(frozen=True)
class CameraSettings:
    """What to ask a V4L2 camera for; 0 or '' leaves the camera's own choice.

    Attributes:
        width, height: frame size, px.
        pixel_format: V4L2 FourCC, e.g. ``MJPG`` or ``YUYV``.
        fps: frame rate, Hz.
    """

    width: int = 0
    height: int = 0
    pixel_format: str = ""
    fps: float = 0.0

    def __post_init__(self):
        if self.pixel_format and len(self.pixel_format) != 4:
            raise SourceError(f"pixel_format: must be a 4-character V4L2 FourCC (MJPG, YUYV, ...) or '', "
                              f"got {self.pixel_format!r}")
        if bool(self.width) != bool(self.height):
            raise SourceError(f"width, height: give both or neither, got {self.width} x {self.height}")


def fourcc_text(code: float) -> str:
    code = int(code)
    return "".join(chr((code >> 8 * k) & 0xFF) for k in range(4)).strip("\0")


def negotiate(cap, wanted: CameraSettings) -> tuple[CameraSettings, list[str]]:
    """Ask ``cap`` for ``wanted`` and read back what it gave: (got, what differs).

    The format goes first: a V4L2 driver takes the frame size and rate per pixel format.
    """
    if wanted.pixel_format:
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*wanted.pixel_format))
    if wanted.width:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, wanted.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, wanted.height)
    if wanted.fps:
        cap.set(cv2.CAP_PROP_FPS, wanted.fps)
    got = CameraSettings(int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
                         fourcc_text(cap.get(cv2.CAP_PROP_FOURCC)), float(cap.get(cv2.CAP_PROP_FPS)))
    differs = []
    if wanted.width and (got.width, got.height) != (wanted.width, wanted.height):
        differs.append(f"size {got.width}x{got.height} px (asked {wanted.width}x{wanted.height})")
    if wanted.pixel_format and got.pixel_format != wanted.pixel_format:
        differs.append(f"pixel format {got.pixel_format!r} (asked {wanted.pixel_format!r})")
    if wanted.fps and abs(got.fps - wanted.fps) > 0.01 * wanted.fps:
        differs.append(f"{got.fps:g} frames/s (asked {wanted.fps:g})")
    return got, differs


def capture_stamp(buffer_ms: float, monotonic_now: float, wall_now: float) -> float:
    """Capture time (s since the epoch) of a grabbed frame.

    ``buffer_ms`` is CAP_PROP_POS_MSEC: for V4L2 the driver's buffer timestamp, on
    CLOCK_MONOTONIC (time.monotonic's clock), taken when the frame was captured; it is moved
    to the epoch by the two clocks' offset read at grab. A timestamp that is not a recent
    monotonic time (0, a media position, a driver on another clock) gives the grab time.
    """
    age = monotonic_now - buffer_ms * 1e-3
    if buffer_ms > 0 and 0.0 <= age < 1.0:
        return wall_now - age
    return wall_now


BY_ID = Path("/dev/v4l/by-id")


def by_id_names(device: str) -> list[str]:
    """The /dev/v4l/by-id links that lead to ``device`` (a /dev/videoN)."""
    if not BY_ID.is_dir():
        return []
    real = os.path.realpath(device)
    return sorted(str(link) for link in BY_ID.iterdir() if os.path.realpath(link) == real)


def device_target(device) -> int | str:
    """An index (int, or a string of digits) or a device path of parameter ``device``."""
    if isinstance(device, int) or (isinstance(device, str) and device.isdigit()):
        return int(device)
    if not isinstance(device, str) or not device:
        raise SourceError(f"device: must be a V4L2 device path (/dev/v4l/by-id/..., /dev/video2) or an index "
                          f">= 0, got {device!r}")
    if not os.path.exists(device):
        known = sorted(str(p) for p in BY_ID.iterdir()) if BY_ID.is_dir() else []
        raise SourceError(f"device: {device} does not exist (cameras by id: {', '.join(known) or 'none'})")
    return device


def describe_device(target) -> tuple[str, bool]:
    """(which camera ``target`` opens, in words; True when that deserves a warning).

    An index opens whichever camera the kernel numbered so, which after a replug or on a
    laptop can be its webcam; a by-id path names one camera.
    """
    if isinstance(target, int):
        node = f"/dev/video{target}"
        names = by_id_names(node) if os.path.exists(node) else []
        if BY_ID.is_dir():
            return (f"device {target} is {node} ({', '.join(names) or 'no /dev/v4l/by-id name'}); an index may "
                    f"open another camera (a laptop webcam) after a replug: give the /dev/v4l/by-id path"), True
        return f"device {target} is {node}", False
    real = os.path.realpath(target)
    names = [n for n in by_id_names(real) if n != target]
    return f"device {target} is {real}" + (f" ({', '.join(names)})" if names else ""), False


class CaptureSource(FrameSource):
    """cv2.VideoCapture of a V4L2 device (index or path) or a video file.

    A device is asked for ``settings`` and ``got`` holds what it gave (``differs``: what it
    refused, in words); a frame size that is not ``expected_size`` (camera_info's, px) is a
    SourceError, since the intrinsics hold at one size only.
    """

    def __init__(self, target, settings: CameraSettings = CameraSettings(), expected_size=None,
                 device: bool | None = None):
        self.target = target
        self.device = isinstance(target, int) if device is None else device
        self.cap = cv2.VideoCapture(target, cv2.CAP_V4L2) if self.device else cv2.VideoCapture(str(target))
        if not self.cap.isOpened():
            raise SourceError(f"cannot open {'camera device' if self.device else 'video'} {target!r}")
        if self.device:
            # one buffer: a queue of stale frames would add its length to the loop's latency
            self.cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self.got, self.differs = negotiate(self.cap, settings)
        if expected_size is not None and (self.got.width, self.got.height) != tuple(expected_size):
            self.cap.release()
            raise SourceError(f"{'camera' if self.device else 'video'} {target}: gives {self.got.width}x"
                              f"{self.got.height} px frames, camera_info is for {expected_size[0]}x"
                              f"{expected_size[1]} px (set width and height, or calibrate at this size)")

    def read(self):
        if not self.cap.grab():
            return None, time.time()
        # both clocks read at grab, before the frame is decoded or processed
        monotonic_now, wall_now = time.monotonic(), time.time()
        stamp = capture_stamp(self.cap.get(cv2.CAP_PROP_POS_MSEC), monotonic_now, wall_now) \
            if self.device else wall_now
        ok, frame = self.cap.retrieve()
        return (frame if ok else None), stamp

    def close(self):
        self.cap.release()


class ImageFolderSource(FrameSource):
    """The files matching a glob pattern, in sorted order; one that does not decode as an
    image is skipped and counted (``unreadable``, ``last_unreadable``)."""

    def __init__(self, pattern: str):
        self.files = sorted(glob.glob(pattern))
        if not self.files:
            raise SourceError(f"no image files match {pattern!r}")
        self.index = 0

    def read(self):
        while self.index < len(self.files):
            path = self.files[self.index]
            self.index += 1
            frame = cv2.imread(path, cv2.IMREAD_COLOR)
            if frame is not None:
                return frame, time.time()
            self.last_unreadable = path
            self.unreadable += 1
        return None, time.time()


def open_source(kind: str, path: str = "", device=0, settings: CameraSettings = CameraSettings(),
                expected_size=None) -> FrameSource:
    """The frame source ``kind`` (device: ``device`` asked for ``settings``, its frame size
    checked against ``expected_size``; video: file ``path``; images: glob ``path``)."""
    if kind == "device":
        return CaptureSource(device_target(device), settings, expected_size, device=True)
    if kind == "video":
        return CaptureSource(path)
    if kind == "images":
        return ImageFolderSource(path)
    raise SourceError(f"source: must be topic, device, video or images, got {kind!r}")


def to_gray(frame: np.ndarray) -> np.ndarray:
    return frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
