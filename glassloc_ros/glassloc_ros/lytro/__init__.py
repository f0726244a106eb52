"""The first-generation Lytro driver core (ROS-free): Wi-Fi protocol, .lfp codec, lenslet model and decoder,
pose stamping and the capture pipeline. See docs/lytro.md."""

from glassloc_ros.lytro.capture import LytroCalibration, encode_calibration, encode_capture
from glassloc_ros.lytro.client import ClientConfig, LytroClient
from glassloc_ros.lytro.driver import CaptureResult, CaptureStatus, LytroCapturer
from glassloc_ros.lytro.errors import (
    CameraConnectionError,
    CameraTimeoutError,
    DecodeError,
    LfpFormatError,
    LfpIntegrityError,
    LytroError,
    ProtocolError,
)
from glassloc_ros.lytro.lenslet import LensletGeometry, extended_camera
from glassloc_ros.lytro.pose import JointStateBuffer, PoseStamper, PoseStatus

__all__ = [
    "CameraConnectionError",
    "CameraTimeoutError",
    "CaptureResult",
    "CaptureStatus",
    "ClientConfig",
    "DecodeError",
    "JointStateBuffer",
    "LensletGeometry",
    "LfpFormatError",
    "LfpIntegrityError",
    "LytroCalibration",
    "LytroCapturer",
    "LytroClient",
    "LytroError",
    "PoseStamper",
    "PoseStatus",
    "ProtocolError",
    "encode_calibration",
    "encode_capture",
    "extended_camera",
]
