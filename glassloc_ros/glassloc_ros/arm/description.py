"""The Fetch robot description (torso + 7-DoF arm + parallel gripper + wrist light-field camera) as URDF.

Kinematics follow ``fetch_description/robots/fetch.urdf`` (the table in ``shared/notes/references.md``); the
shapes are primitives (boxes and cylinders) sized roughly like the real links, so that the same file serves
Pinocchio (kinematics, coal collision checking) and pybullet (physics). The wrist camera is a Lytro-sized box
on top of the gripper; its centre-view optical frame ``lf_camera_optical`` (x right, y down, z forward) is
placed by the hand-eye extrinsics (``config/hand_eye.yaml``).

Frames that other parts of the graph use:

- ``base_link``: robot base on the floor, x forward, z up.
- ``gripper_link``: Fetch's gripper frame (x along the fingers, fingers close along y).
- ``grasp_link``: the GlassLoc gripper frame of ``glassloc_msgs/Grasp``: x = approach (= gripper_link x),
  z = closing direction (= gripper_link y), y = z cross x; origin midway between the finger pads.
- ``lf_camera_optical``: centre-view optical frame of the wrist light-field camera.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Arm joints the planner moves, in the order used everywhere (IK vectors, trajectories).
ARM_JOINTS: tuple[str, ...] = (
    "torso_lift_joint",
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)
FINGER_JOINTS: tuple[str, ...] = ("l_gripper_finger_joint", "r_gripper_finger_joint")
#: Joints with no position limit on the real Fetch (URDF ``continuous``).
CONTINUOUS_JOINTS: frozenset[str] = frozenset({"upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint"})

#: Maximum finger travel (metres, each finger); the opening between the pads is twice the finger position.
FINGER_MAX_M = 0.05
#: Inner pad faces at ``y = +-q`` in gripper_link (q = finger joint position).
FINGER_PAD_THICKNESS_M = 0.014


@dataclass(frozen=True)
class JointSpec:
    """One joint of the published Fetch kinematics (metres, radians, N or Nm)."""

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    velocity: float
    effort: float


JOINTS: tuple[JointSpec, ...] = (
    JointSpec("torso_lift_joint", "prismatic", "base_link", "torso_lift_link", (-0.086875, 0, 0.37743),
              (0, 0, 1), 0.0, 0.38615, 0.1, 450.0),
    JointSpec("shoulder_pan_joint", "revolute", "torso_lift_link", "shoulder_pan_link", (0.119525, 0, 0.34858),
              (0, 0, 1), -1.6056, 1.6056, 1.256, 33.82),
    JointSpec("shoulder_lift_joint", "revolute", "shoulder_pan_link", "shoulder_lift_link", (0.117, 0, 0.06),
              (0, 1, 0), -1.221, 1.518, 1.454, 131.76),
    JointSpec("upperarm_roll_joint", "continuous", "shoulder_lift_link", "upperarm_roll_link", (0.219, 0, 0),
              (1, 0, 0), -math.inf, math.inf, 1.571, 76.94),
    JointSpec("elbow_flex_joint", "revolute", "upperarm_roll_link", "elbow_flex_link", (0.133, 0, 0),
              (0, 1, 0), -2.251, 2.251, 1.521, 66.18),
    JointSpec("forearm_roll_joint", "continuous", "elbow_flex_link", "forearm_roll_link", (0.197, 0, 0),
              (1, 0, 0), -math.inf, math.inf, 1.571, 29.35),
    JointSpec("wrist_flex_joint", "revolute", "forearm_roll_link", "wrist_flex_link", (0.1245, 0, 0),
              (0, 1, 0), -2.16, 2.16, 2.268, 25.7),
    JointSpec("wrist_roll_joint", "continuous", "wrist_flex_link", "wrist_roll_link", (0.1385, 0, 0),
              (1, 0, 0), -math.inf, math.inf, 2.268, 7.36),
    JointSpec("l_gripper_finger_joint", "prismatic", "gripper_link", "l_gripper_finger_link", (0, 0.015425, 0),
              (0, 1, 0), 0.0, FINGER_MAX_M, 0.05, 60.0),
    JointSpec("r_gripper_finger_joint", "prismatic", "gripper_link", "r_gripper_finger_link", (0, -0.015425, 0),
              (0, -1, 0), 0.0, FINGER_MAX_M, 0.05, 60.0),
)  # fmt: skip

GRIPPER_XYZ = (0.16645, 0.0, 0.0)  # wrist_roll_link -> gripper_link (fixed)
GRASP_RPY = (-math.pi / 2, 0.0, 0.0)  # gripper_link -> grasp_link: x_g = x, y_g = -z, z_g = y

# Link shapes: (kind, size, xyz, rpy, mass kg). Cylinders are (radius, length) along their local z; rpy (0, pi/2, 0)
# lays them along the link's x axis. Sizes approximate the real Fetch links.
_ALONG_X = (0.0, math.pi / 2, 0.0)
_LINK_SHAPES: dict[str, tuple[str, tuple, tuple, tuple, float]] = {
    "base_link": ("cylinder", (0.28, 0.36), (-0.02, 0.0, 0.18), (0, 0, 0), 70.0),
    "torso_fixed_link": ("box", (0.26, 0.30, 0.66), (-0.09, 0.0, 0.69), (0, 0, 0), 10.0),
    "torso_lift_link": ("box", (0.22, 0.26, 0.40), (-0.02, 0.0, 0.18), (0, 0, 0), 10.0),
    "shoulder_pan_link": ("box", (0.16, 0.12, 0.14), (0.06, 0.0, 0.04), (0, 0, 0), 2.5),
    "shoulder_lift_link": ("cylinder", (0.055, 0.20), (0.11, 0.0, 0.0), _ALONG_X, 2.8),
    "upperarm_roll_link": ("cylinder", (0.05, 0.12), (0.07, 0.0, 0.0), _ALONG_X, 2.3),
    "elbow_flex_link": ("cylinder", (0.05, 0.18), (0.10, 0.0, 0.0), _ALONG_X, 2.1),
    "forearm_roll_link": ("cylinder", (0.045, 0.10), (0.06, 0.0, 0.0), _ALONG_X, 1.7),
    "wrist_flex_link": ("cylinder", (0.045, 0.12), (0.07, 0.0, 0.0), _ALONG_X, 1.6),
    "wrist_roll_link": ("cylinder", (0.04, 0.05), (0.03, 0.0, 0.0), _ALONG_X, 1.4),
    "gripper_link": ("box", (0.08, 0.13, 0.06), (-0.07, 0.0, 0.0), (0, 0, 0), 1.5),
    "l_gripper_finger_link": ("box", (0.06, FINGER_PAD_THICKNESS_M, 0.026),
                              (0.0, -0.015425 + FINGER_PAD_THICKNESS_M / 2, 0.0), (0, 0, 0), 0.08),
    "r_gripper_finger_link": ("box", (0.06, FINGER_PAD_THICKNESS_M, 0.026),
                              (0.0, 0.015425 - FINGER_PAD_THICKNESS_M / 2, 0.0), (0, 0, 0), 0.08),
    "lf_camera_link": ("box", (0.112, 0.041, 0.041), (-0.056, 0.0, 0.0), (0, 0, 0), 0.2),
}  # fmt: skip
_COLOURS = {
    "base_link": "0.6 0.6 0.6 1",
    "torso_fixed_link": "0.9 0.9 0.9 1",
    "torso_lift_link": "0.9 0.9 0.9 1",
    "lf_camera_link": "0.2 0.3 0.8 1",
}


@dataclass(frozen=True)
class HandEye:
    """Pose of the camera's centre-view optical frame in ``parent_frame`` (metres, roll-pitch-yaw radians)."""

    parent_frame: str = "gripper_link"
    xyz: tuple[float, float, float] = (-0.08, 0.0, 0.07)
    rpy: tuple[float, float, float] = (-math.pi / 2, 0.0, -math.pi / 2)

    def __post_init__(self) -> None:
        if len(self.xyz) != 3 or len(self.rpy) != 3:
            raise ValueError("hand-eye xyz and rpy must have 3 values each")
        if not all(math.isfinite(float(v)) for v in (*self.xyz, *self.rpy)):
            raise ValueError("hand-eye extrinsics must be finite")

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) T_parent_cam."""
        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(self.rpy)
        T[:3, 3] = self.xyz
        return T


def rpy_to_matrix(rpy: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def config_dir() -> Path | None:
    """The workspace ``config/`` folder: $GLASSLOC_ROOT/config, the source tree, or the installed share dir."""
    candidates = []
    if os.environ.get("GLASSLOC_ROOT"):
        candidates.append(Path(os.environ["GLASSLOC_ROOT"]) / "config")
    candidates.append(Path(__file__).resolve().parents[3] / "config")
    for c in candidates:
        if (c / "hand_eye.yaml").is_file():
            return c
    try:
        from ament_index_python.packages import get_package_share_directory  # ROS install only

        c = Path(get_package_share_directory("glassloc_ros")) / "config"
    except (ImportError, LookupError, ValueError, OSError):
        return None
    if (c / "hand_eye.yaml").is_file():
        return c
    return None


def load_hand_eye(path: str | os.PathLike | None = None) -> HandEye:
    """Read hand-eye extrinsics from a YAML file (default ``config/hand_eye.yaml``; built-in default if absent).

    The file is a ROS parameter file; the values live under ``/**: ros__parameters: hand_eye:`` with keys
    ``parent_frame``, ``xyz`` (metres) and ``rpy`` (radians), or at top level under ``hand_eye:``.
    """
    import yaml

    if path is None:
        d = config_dir()
        if d is None:
            return HandEye()
        path = d / "hand_eye.yaml"
    with open(path, encoding="utf-8") as f:
        doc = yaml.safe_load(f) or {}
    section = doc.get("hand_eye")
    if section is None:
        for v in doc.values():
            if isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict):
                section = v["ros__parameters"].get("hand_eye")
                if section is not None:
                    break
    if not isinstance(section, dict):
        raise ValueError(f"{path}: no 'hand_eye' section with parent_frame, xyz, rpy")
    he = HandEye(
        parent_frame=str(section.get("parent_frame", "gripper_link")),
        xyz=tuple(float(v) for v in section["xyz"]),
        rpy=tuple(float(v) for v in section["rpy"]),
    )
    if he.parent_frame not in ("gripper_link", "wrist_roll_link"):
        raise ValueError(f"hand-eye parent_frame must be gripper_link or wrist_roll_link, got {he.parent_frame!r}")
    return he


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def _geometry(kind: str, size: tuple) -> str:
    if kind == "box":
        return f'<box size="{_fmt(size)}"/>'
    return f'<cylinder radius="{size[0]:.9g}" length="{size[1]:.9g}"/>'


def _inertia(kind: str, size: tuple, m: float) -> str:
    if kind == "box":
        x, y, z = size
        ixx, iyy, izz = m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12
    else:
        r, h = size
        ixx = iyy = m * (3 * r * r + h * h) / 12
        izz = m * r * r / 2
    return f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>'


def _link(name: str) -> str:
    if name not in _LINK_SHAPES:
        # Frame-only link: tiny inertia so pybullet treats it as a proper body.
        return (
            f'  <link name="{name}"><inertial><mass value="0.001"/>'
            '<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial></link>\n'
        )
    kind, size, xyz, rpy, mass = _LINK_SHAPES[name]
    geom = _geometry(kind, size)
    origin = f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
    colour = _COLOURS.get(name, "0.85 0.85 0.85 1")
    return (
        f'  <link name="{name}">\n'
        f'    <inertial><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/><mass value="{mass}"/>'
        f"{_inertia(kind, size, mass)}</inertial>\n"
        f'    <visual>{origin}<geometry>{geom}</geometry><material name="{name}_mat"><color rgba="{colour}"/>'
        "</material></visual>\n"
        f"    <collision>{origin}<geometry>{geom}</geometry></collision>\n"
        "  </link>\n"
    )


def _fixed(name: str, parent: str, child: str, xyz, rpy=(0.0, 0.0, 0.0)) -> str:
    return (
        f'  <joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/></joint>\n'
    )


def fetch_urdf(hand_eye: HandEye | None = None, *, continuous_as_revolute: bool = False) -> str:
    """The URDF text of the Fetch torso, arm, gripper and wrist light-field camera.

    Parameters
    ----------
    hand_eye
        Camera extrinsics (default: :func:`load_hand_eye`).
    continuous_as_revolute
        Write the three roll joints as ``revolute`` with limits of +-4 pi instead of ``continuous``: Pinocchio
        then keeps one angle per joint (nq == nv) and never silently breaks a (cos, sin) pair when joint
        vectors are clipped. Roll angles are unbounded on the robot; the planner wraps them to the nearest
        equivalent of the current angle.
    """
    he = load_hand_eye() if hand_eye is None else hand_eye
    links = ["base_link", "torso_fixed_link"] + [j.child for j in JOINTS]
    links += ["gripper_link", "grasp_link", "lf_camera_link", "lf_camera_optical"]
    out = ['<?xml version="1.0"?>\n', '<robot name="fetch_glassloc">\n']
    for name in dict.fromkeys(links):
        out.append(_link(name))
    out.append(_fixed("torso_fixed_joint", "base_link", "torso_fixed_link", (0, 0, 0)))
    for j in JOINTS:
        jtype = j.type
        lower, upper = j.lower, j.upper
        if jtype == "continuous" and continuous_as_revolute:
            jtype, lower, upper = "revolute", -4 * math.pi, 4 * math.pi
        limit = f'<limit effort="{j.effort}" velocity="{j.velocity}"'
        limit += f' lower="{lower:.9g}" upper="{upper:.9g}"/>' if jtype != "continuous" else "/>"
        out.append(
            f'  <joint name="{j.name}" type="{jtype}"><parent link="{j.parent}"/><child link="{j.child}"/>'
            f'<origin xyz="{_fmt(j.xyz)}" rpy="0 0 0"/><axis xyz="{_fmt(j.axis)}"/>{limit}</joint>\n'
        )
        if j.name == "wrist_roll_joint":
            out.append(_fixed("gripper_axis", "wrist_roll_link", "gripper_link", GRIPPER_XYZ))
    out.append(_fixed("grasp_joint", "gripper_link", "grasp_link", (0, 0, 0), GRASP_RPY))
    # Camera body behind the optical frame, along the optical axis; both fixed to the hand-eye parent.
    T = he.matrix
    body = np.eye(4)
    body[:3, :3] = T[:3, :3] @ rpy_to_matrix((-math.pi / 2, 0.0, -math.pi / 2)).T  # body x = optical z
    body[:3, 3] = T[:3, 3]
    out.append(_fixed("lf_camera_optical_joint", he.parent_frame, "lf_camera_optical", he.xyz, he.rpy))
    out.append(_fixed("lf_camera_joint", he.parent_frame, "lf_camera_link", body[:3, 3], matrix_to_rpy(body[:3, :3])))
    out.append("</robot>\n")
    return "".join(out)


def matrix_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix` (URDF roll-pitch-yaw)."""
    R = np.asarray(R, dtype=np.float64)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:
        return (math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0)
    return (math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0]))


#: The shipped URDF (default hand-eye), regenerated by ``python -m glassloc_ros.arm.description``.
URDF_PATH = Path(__file__).with_name("fetch_glassloc.urdf")


def write_urdf(path: str | os.PathLike, hand_eye: HandEye | None = None, **kwargs) -> Path:
    """Write :func:`fetch_urdf` to ``path`` (atomically) and return it."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(fetch_urdf(hand_eye, **kwargs), encoding="utf-8")
    tmp.replace(path)
    return path


if __name__ == "__main__":
    print(write_urdf(URDF_PATH, HandEye()))
