"""sensor_msgs Image / CameraInfo <-> numpy and CameraModel (no cv_bridge in this set-up)."""
from __future__ import annotations

import cv2
import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from .camera import CameraModel

_CHANNELS = {"mono8": 1, "bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4}
# Packed 4:2:2 as the standard camera drivers publish it (sensor_msgs image_encodings): usb_cam's
# pixel_format 'uyvy' is 'yuv422' (bytes U0 Y0 V0 Y1), its 'yuyv' and v4l2_camera's YUYV are
# 'yuv422_yuy2' (bytes Y0 U0 Y1 V0); newer sensor_msgs also spell them 'uyvy' and 'yuyv'.
_YUV422 = {"yuv422": cv2.COLOR_YUV2BGR_UYVY, "uyvy": cv2.COLOR_YUV2BGR_UYVY,
           "yuv422_yuy2": cv2.COLOR_YUV2BGR_YUY2, "yuyv": cv2.COLOR_YUV2BGR_YUY2}
_CHANNELS.update({name: 2 for name in _YUV422})

#: Largest frame the estimator takes, checked on the message's header fields before its data
#: are touched. The rig camera is 640 x 480 (0.9 MB bgr8); 4096 px a side holds a 4K/DCI
#: (4096 x 2160) or 12 Mpx (4000 x 3000) camera, 40-55 times its pixels (detection time grows
#: with them: 231 frames/s at 640 x 480, bench/bench_vision.py). 64 MiB is a 4096 x 4096 bgra8
#: frame: a bigger message is padding or a fault. Converting and detecting take a few copies
#: of a frame, so the limits bound the node's memory per frame to a few hundred MB.
MAX_FRAME_SIDE = 4096
MAX_FRAME_BYTES = 4096 * 4096 * 4


def frame_size_problem(width: int, height: int, data_bytes: int) -> str:
    """Why a frame of this size is refused ('' when it is not): more than MAX_FRAME_SIDE px a
    side or more than MAX_FRAME_BYTES of data."""
    if width > MAX_FRAME_SIDE or height > MAX_FRAME_SIDE:
        return (f"frame too large: {width}x{height} px, at most {MAX_FRAME_SIDE}x{MAX_FRAME_SIDE} px "
                f"are taken")
    if data_bytes > MAX_FRAME_BYTES:
        return f"frame too large: {data_bytes} data bytes, at most {MAX_FRAME_BYTES} (64 MiB) are taken"
    return ""


def image_to_array(msg: Image) -> np.ndarray:
    """Grey or BGR uint8 array (height, width[, 3]) of an Image (mono8, bgr8, rgb8, bgra8, rgba8,
    packed YUV 4:2:2); ValueError naming the field when it is unusable
    (also one beyond :func:`frame_size_problem`'s limits, before any data are copied)."""
    too_large = frame_size_problem(msg.width, msg.height, len(msg.data))
    if too_large:
        raise ValueError(f"image: {too_large}")
    if msg.encoding not in _CHANNELS:
        raise ValueError(f"image.encoding: {msg.encoding!r} is not supported ({', '.join(_CHANNELS)})")
    ch = _CHANNELS[msg.encoding]
    if msg.encoding in _YUV422 and msg.width % 2:
        raise ValueError(f"image.width: {msg.encoding} packs pixel pairs, so the width must be even, "
                         f"got {msg.width}")
    if msg.step < msg.width * ch or len(msg.data) < msg.step * msg.height or msg.width == 0 or msg.height == 0:
        raise ValueError(f"image: {len(msg.data)} data bytes do not hold {msg.height} rows of step {msg.step} "
                         f"for width {msg.width} {msg.encoding}")
    rows = np.frombuffer(bytes(msg.data), np.uint8)[:msg.step * msg.height].reshape(msg.height, msg.step)
    img = rows[:, :msg.width * ch].reshape(msg.height, msg.width, ch) if ch > 1 else rows[:, :msg.width]
    if msg.encoding == "rgb8":
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if msg.encoding in _YUV422:
        return cv2.cvtColor(np.ascontiguousarray(img), _YUV422[msg.encoding])
    if msg.encoding in ("bgra8", "rgba8"):
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR if msg.encoding == "bgra8" else cv2.COLOR_RGBA2BGR)
    return img


def array_to_image(frame: np.ndarray, stamp, frame_id: str) -> Image:
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = frame.shape[:2]
    msg.encoding = "mono8" if frame.ndim == 2 else "bgr8"
    msg.step = msg.width * (1 if frame.ndim == 2 else 3)
    msg.data = np.ascontiguousarray(frame).tobytes()
    return msg


def camera_info_msg(camera: CameraModel, stamp, frame_id: str) -> CameraInfo:
    msg = CameraInfo()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.width, msg.height = camera.width, camera.height
    msg.distortion_model = camera.distortion_model
    msg.d = [float(v) for v in camera.distortion]
    msg.k = [float(v) for v in camera.camera_matrix.reshape(-1)]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [float(v) for v in camera.projection_matrix.reshape(-1)]
    return msg


def uncalibrated_camera_info_msg(width: int, height: int, stamp, frame_id: str) -> CameraInfo:
    """The camera_info of an uncalibrated camera, as camera drivers publish it without a
    calibration file: the size, K, P and D zero (camera_from_msg refuses it)."""
    msg = CameraInfo()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = "plumb_bob"
    return msg


def camera_from_msg(msg: CameraInfo) -> CameraModel:
    """CameraModel of a CameraInfo (ValueError naming the field when it is uncalibrated or bad)."""
    if msg.k[0] == 0:
        raise ValueError("camera_info.k: the camera is uncalibrated (K[0] == 0)")
    return CameraModel.from_camera_info(msg.width, msg.height, msg.k, msg.d, name=msg.header.frame_id or "camera")
