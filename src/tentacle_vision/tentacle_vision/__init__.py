"""tentacle_vision: the overhead camera as the rig's joint encoder.

Pure modules (no ROS): camera (intrinsics, camera_info YAML), layout (tag map and its
calibration), geometry, detector (ArUco + edge-refined corners), estimator (frames to θ_J
and the end effector), calibration, sources (camera, video, image folder). ROS shells:
estimator_node (joint_estimator), images (sensor_msgs/Image conversion). The rendered camera
that stands in for the real one is :mod:`tentacle_sim.renderer`.
"""
from .camera import CameraError, CameraModel
from .estimator import Estimate, JointEstimator
from .layout import Checks, LayoutError, TagCalibration, TagLayout

__all__ = ["CameraError", "CameraModel", "Estimate", "JointEstimator", "Checks", "LayoutError",
           "TagCalibration", "TagLayout"]
