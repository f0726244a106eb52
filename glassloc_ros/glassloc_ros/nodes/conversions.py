"""Conversions between glassloc_msgs / geometry_msgs and the ROS-free core types, done once at the boundary."""

from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from glassloc_msgs.msg import DepthLikelihoodVolume
from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_ros.geometry import matrix_from_quaternion, quaternion_from_matrix
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lightfield.lightfield import LightFieldFormatError

# Encodings accepted for sub-aperture views, with their numpy dtype and full-scale value.
_ENCODINGS = {"rgb8": (np.uint8, 255.0), "rgb16": (np.dtype(">u2"), 65535.0), "32FC3": (np.float32, 1.0)}


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def pose_to_matrix(pose: Pose) -> np.ndarray:
    """geometry_msgs/Pose -> (4, 4) homogeneous transform. Raises ValueError on NaN or a zero quaternion."""
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
    t = np.array([pose.position.x, pose.position.y, pose.position.z])
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise ValueError("pose contains NaN or infinite values")
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(q)
    T[:3, 3] = t
    return T


# How far from 1 the norm of a quaternion in a request may be (tf2's validateQuaternion tolerance). Further off, the
# client most likely sent something else (Euler angles, an all-zero default), and the request is refused.
QUATERNION_NORM_TOLERANCE = 0.01


def checked_pose_to_matrix(pose: Pose, what: str) -> np.ndarray:
    """A request's geometry_msgs/Pose -> (4, 4), or ValueError naming ``what`` and the problem (NaN or inf, a zero
    or non-unit quaternion). :func:`pose_to_matrix` normalises any non-zero quaternion; requests use this."""
    try:
        T = pose_to_matrix(pose)
    except ValueError as err:
        raise ValueError(f"{what}: {err}") from err
    q = pose.orientation
    norm = float(np.linalg.norm([q.x, q.y, q.z, q.w]))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(f"{what}: quaternion norm is {norm:.6g}, not 1 (x, y, z, w of a unit quaternion expected)")
    return T


def matrix_to_pose(T: np.ndarray) -> Pose:
    """(4, 4) homogeneous transform -> geometry_msgs/Pose."""
    T = np.asarray(T, dtype=np.float64)
    q = quaternion_from_matrix(T[:3, :3])
    return Pose(
        position=Point(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def image_to_array(img: Image) -> np.ndarray:
    """sensor_msgs/Image (rgb8, rgb16 or 32FC3) -> (H, W, 3) float32 in [0, 1]."""
    if img.encoding not in _ENCODINGS:
        raise LightFieldFormatError(f"unsupported view encoding '{img.encoding}' (use one of {sorted(_ENCODINGS)})")
    dtype, scale = _ENCODINGS[img.encoding]
    dtype = np.dtype(dtype)
    if img.encoding == "rgb16" and not img.is_bigendian:
        dtype = dtype.newbyteorder("<")
    if img.encoding == "32FC3" and img.is_bigendian:
        dtype = dtype.newbyteorder(">")
    row_bytes = img.width * 3 * dtype.itemsize
    if img.step < row_bytes or len(img.data) < img.step * img.height:
        raise LightFieldFormatError(
            f"image data too short: {len(img.data)} bytes for {img.height} rows of step {img.step} "
            f"(need at least {row_bytes} per row)"
        )
    buf = np.frombuffer(img.data, np.uint8)
    rows = buf[: img.step * img.height].reshape(img.height, img.step)[:, :row_bytes]
    arr = np.ascontiguousarray(rows).view(dtype).reshape(img.height, img.width, 3)
    return (arr.astype(np.float32) / np.float32(scale)).astype(np.float32)


def array_to_image(arr: np.ndarray, *, encoding: str = "rgb16", header: Header | None = None) -> Image:
    """(H, W, 3) float image in [0, 1] -> sensor_msgs/Image with the given encoding (values are clipped)."""
    if encoding not in _ENCODINGS:
        raise ValueError(f"unsupported encoding '{encoding}' (use one of {sorted(_ENCODINGS)})")
    a = np.asarray(arr)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
    dtype, scale = _ENCODINGS[encoding]
    if encoding == "32FC3":
        data = np.ascontiguousarray(a, dtype=np.float32)
        bigendian = False
    else:
        data = np.round(np.clip(a, 0.0, 1.0) * scale).astype(dtype)
        bigendian = encoding == "rgb16"
    h, w = a.shape[:2]
    img = Image(
        height=h, width=w, encoding=encoding, is_bigendian=int(bigendian), step=w * 3 * np.dtype(dtype).itemsize
    )
    if header is not None:
        img.header = header
    # array.array from bytes is a memcpy; a plain bytes/list assignment would be type-checked element-wise.
    img.data = array.array("B", data.tobytes())
    return img


def lightfield_to_msg(lf: LightField, *, encoding: str = "rgb16", include_raw: bytes | None = None) -> LightFieldMsg:
    """Core LightField -> glassloc_msgs/LightField (views row-major, s * grid + t)."""
    cam = lf.camera
    header = Header(stamp=ns_to_stamp(lf.stamp_ns), frame_id=lf.frame_id)
    msg = LightFieldMsg(
        header=header,
        world_frame_id=lf.world_frame_id,
        camera_pose=matrix_to_pose(lf.T_world_cam),
        fx=float(cam.fx),
        fy=float(cam.fy),
        cx=float(cam.cx),
        cy=float(cam.cy),
        grid_rows=cam.grid,
        grid_cols=cam.grid,
        baseline_m=float(cam.baseline_m),
        focal_plane_depth_m=float(cam.focal_plane_depth_m),
        capture_id=lf.capture_id,
        lfp_path=lf.lfp_path,
    )
    msg.views = [
        array_to_image(lf.views[s, t], encoding=encoding, header=header)
        for s in range(cam.grid)
        for t in range(cam.grid)
    ]
    if include_raw:
        msg.lfp_data = array.array("B", bytes(include_raw))
    return msg


def lightfield_from_msg(msg: LightFieldMsg) -> LightField:
    """glassloc_msgs/LightField -> core LightField. Malformed messages raise LightFieldFormatError."""
    if msg.grid_rows != msg.grid_cols:
        raise LightFieldFormatError(
            f"only square sub-aperture grids are supported, got {msg.grid_rows}x{msg.grid_cols}"
        )
    grid = int(msg.grid_rows)
    if grid == 0 or len(msg.views) != grid * grid:
        raise LightFieldFormatError(f"expected grid_rows * grid_cols = {grid * grid} views, got {len(msg.views)}")
    sizes = {(v.height, v.width) for v in msg.views}
    if len(sizes) != 1:
        raise LightFieldFormatError(f"all views must have the same size, got {sorted(sizes)}")
    ((height, width),) = sizes
    try:
        camera = LightFieldCamera(
            width=int(width),
            height=int(height),
            fx=msg.fx,
            fy=msg.fy,
            cx=msg.cx,
            cy=msg.cy,
            grid=grid,
            baseline_m=msg.baseline_m,
            focal_plane_depth_m=msg.focal_plane_depth_m,
        )
        T = pose_to_matrix(msg.camera_pose)
    except ValueError as err:
        raise LightFieldFormatError(f"bad light-field camera or pose: {err}") from err
    views = np.stack([image_to_array(v) for v in msg.views]).reshape(grid, grid, height, width, 3)
    return LightField(
        views=views,
        camera=camera,
        T_world_cam=T,
        stamp_ns=stamp_to_ns(msg.header.stamp),
        frame_id=msg.header.frame_id,
        world_frame_id=msg.world_frame_id,
        capture_id=msg.capture_id,
        lfp_path=msg.lfp_path,
    )


def volume_to_msg(
    likelihood: np.ndarray,
    *,
    T_world_grid: np.ndarray,
    voxel_size_m: float,
    frame_id: str,
    stamp_ns: int = 0,
    capture_ids: list[str] | None = None,
    reflection_suppressed: bool = False,
    tau: float = 0.0,
    normalisation: str = "",
    ray_range: str = "",
    cost_window_px: int = 0,
    fusion: str = "",
) -> DepthLikelihoodVolume:
    """(X, Y, Z) float32 likelihood grid -> DepthLikelihoodVolume (C order over x, y, z); ``normalisation``,
    ``ray_range``, ``cost_window_px`` and ``fusion`` are the ``DLVConfig`` options it was built with ("" / 0 =
    not stated)."""
    vol = np.asarray(likelihood, dtype=np.float32)
    if vol.ndim != 3:
        raise ValueError(f"likelihood must be a 3-D (X, Y, Z) array, got shape {vol.shape}")
    msg = DepthLikelihoodVolume(
        header=Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame_id),
        origin=matrix_to_pose(T_world_grid),
        voxel_size_m=float(voxel_size_m),
        size_x=vol.shape[0],
        size_y=vol.shape[1],
        size_z=vol.shape[2],
        capture_ids=list(capture_ids or []),
        reflection_suppressed=reflection_suppressed,
        tau=float(tau),
        normalisation=str(normalisation),
        ray_range=str(ray_range),
        cost_window_px=int(cost_window_px),
        fusion=str(fusion),
    )
    msg.data = array.array("f", np.ascontiguousarray(vol).tobytes())
    return msg


def volume_from_msg(msg: DepthLikelihoodVolume) -> tuple[np.ndarray, np.ndarray, float]:
    """DepthLikelihoodVolume -> ((X, Y, Z) float32 likelihood, (4, 4) T_world_grid, voxel size in metres)."""
    shape = (int(msg.size_x), int(msg.size_y), int(msg.size_z))
    data = np.frombuffer(msg.data, dtype=np.float32) if len(msg.data) else np.zeros(0, np.float32)
    if data.size != shape[0] * shape[1] * shape[2]:
        raise ValueError(f"volume has {data.size} values, expected {shape[0]}*{shape[1]}*{shape[2]}")
    if not msg.voxel_size_m > 0:
        raise ValueError(f"voxel_size_m must be positive, got {msg.voxel_size_m}")
    return data.reshape(shape), pose_to_matrix(msg.origin), float(msg.voxel_size_m)
