"""Pinocchio model of the Fetch arm: forward kinematics, damped-least-squares IK, coal collision checks.

Joint vectors handed in and out of this module are *arm vectors*: ``(8,)`` float64 in the order of
:data:`~glassloc_ros.arm.description.ARM_JOINTS` (torso metres, the rest radians). Pinocchio's own ``q`` adds the
two finger joints; it is built from a URDF where the roll joints are bounded revolutes (nq == nv), so clipping
never breaks a configuration. Roll joints stay unbounded for the planner: IK wraps them to the equivalent angle
nearest the seed.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from glassloc_ros.arm.description import (
    ARM_JOINTS,
    CONTINUOUS_JOINTS,
    FINGER_JOINTS,
    JOINTS,
    HandEye,
    fetch_urdf,
    load_hand_eye,
)
from glassloc_ros.geometry import check_transform


class ArmInputError(ValueError):
    """Bad input to the arm core: wrong lengths, unknown joints, NaN values, non-rigid poses."""


class PlanningCanceledError(RuntimeError):
    """A planning call was stopped by its ``should_stop`` callable (a cancel request); no result exists."""


def check_stop(should_stop: Callable[[], bool] | None, where: str) -> None:
    """Raise :class:`PlanningCanceledError` naming ``where`` when ``should_stop`` is given and returns True."""
    if should_stop is not None and should_stop():
        raise PlanningCanceledError(f"planning canceled during {where}")


class IKStatus(enum.Enum):
    SUCCESS = "success"
    UNREACHABLE = "unreachable"  # no restart converged within tolerance and limits
    COLLISION = "collision"  # solutions exist but every one collides with the scene or the robot


@dataclass
class IKResult:
    """Outcome of :meth:`FetchKinematics.solve_ik` (expected failures are values, not exceptions)."""

    status: IKStatus
    q: np.ndarray | None  # (8,) arm vector when SUCCESS
    reason: str = ""
    position_error_m: float = math.inf
    rotation_error_rad: float = math.inf
    attempts: int = 0
    solve_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.status is IKStatus.SUCCESS


@dataclass(frozen=True)
class Obstacle:
    """A primitive obstacle in base_link: ``box`` size (x, y, z), ``cylinder`` (radius, length along z), or
    ``sphere`` (radius,); ``T_base_obj`` (4, 4) places its centre (metres)."""

    name: str
    kind: str
    size: tuple[float, ...]
    T_base_obj: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        expected = {"box": 3, "cylinder": 2, "sphere": 1}
        if self.kind not in expected:
            raise ArmInputError(f"obstacle {self.name!r}: kind must be box, cylinder or sphere, got {self.kind!r}")
        if len(self.size) != expected[self.kind] or not all(float(s) > 0 for s in self.size):
            raise ArmInputError(f"obstacle {self.name!r}: {self.kind} needs {expected[self.kind]} positive sizes")
        check_pose(self.T_base_obj, f"obstacle {self.name!r} pose")


def check_pose(T: np.ndarray, what: str = "pose") -> np.ndarray:
    """Validate a (4, 4) rigid transform; return it as float64 (ArmInputError otherwise)."""
    return check_transform(T, what, error=ArmInputError)


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of the arm vector (8,). Continuous joints have infinite position bounds."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    continuous: np.ndarray  # (8,) bool

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """Clip bounded joints into their limits; continuous joints pass unchanged."""
        return np.clip(np.asarray(q, dtype=np.float64), self.lower, self.upper)

    def within(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=np.float64)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))


def arm_limits() -> JointLimits:
    spec = {j.name: j for j in JOINTS}
    return JointLimits(
        lower=np.array([spec[n].lower for n in ARM_JOINTS]),
        upper=np.array([spec[n].upper for n in ARM_JOINTS]),
        velocity=np.array([spec[n].velocity for n in ARM_JOINTS]),
        continuous=np.array([n in CONTINUOUS_JOINTS for n in ARM_JOINTS]),
    )


def wrap_near(q: np.ndarray, reference: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """Shift continuous joints of ``q`` by multiples of 2 pi to lie within pi of ``reference``."""
    q = np.array(q, dtype=np.float64)
    d = q - reference
    q[continuous] = reference[continuous] + (d[continuous] + np.pi) % (2 * np.pi) - np.pi
    return q


def _geometry_name(name: str) -> str:
    """A collision geometry's name as reported: a robot link's without the ``_0`` that Pinocchio appends to the
    URDF's link geometries; an obstacle's (``obstacle:``) or carried object's (``attached:``) as given, so that
    ``placed_0`` or ``column_0`` stays itself."""
    return name if name.startswith(("obstacle:", "attached:")) else name.removesuffix("_0")


class FetchKinematics:
    """A fixed Pinocchio model + data buffer of the Fetch, with a scene of obstacles for collision checks.

    Not thread-safe (one data buffer): give each thread its own instance.
    """

    def __init__(self, hand_eye: HandEye | None = None, *, self_collision: bool = True) -> None:
        self.hand_eye = load_hand_eye() if hand_eye is None else hand_eye
        urdf = fetch_urdf(self.hand_eye, continuous_as_revolute=True)
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        self.geom_model = pin.buildGeomFromUrdfString(self.model, urdf, pin.GeometryType.COLLISION)
        self.limits = arm_limits()
        self._idx_q = np.array([self.model.idx_qs[self.model.getJointId(n)] for n in ARM_JOINTS])
        self._idx_v = np.array([self.model.idx_vs[self.model.getJointId(n)] for n in ARM_JOINTS])
        self._finger_q = np.array([self.model.idx_qs[self.model.getJointId(n)] for n in FINGER_JOINTS])
        self._robot_geoms = {o.name: i for i, o in enumerate(self.geom_model.geometryObjects)}
        self._obstacle_ids: dict[str, int] = {}
        self._self_collision = self_collision
        self.obstacles: list[Obstacle] = []
        self.attached: Obstacle | None = None
        self._attached_id: int | None = None
        self._rebuild_pairs()

    # ----------------------------------------------------------------------------------------------- joints
    def arm_vector(self, joint_names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
        """(8,) arm vector from named positions (e.g. a JointState); extra names are ignored."""
        names = list(joint_names)
        pos = np.asarray(positions, dtype=np.float64).reshape(-1)
        if len(names) != pos.size:
            raise ArmInputError(f"{len(names)} joint names but {pos.size} positions")
        lookup = dict(zip(names, pos, strict=True))
        missing = [n for n in ARM_JOINTS if n not in lookup]
        if missing:
            raise ArmInputError(f"joint state lacks arm joints {missing}")
        q = np.array([lookup[n] for n in ARM_JOINTS])
        if not np.all(np.isfinite(q)):
            raise ArmInputError("arm joint positions contain NaN or infinite values")
        return q

    def _full_q(self, q_arm: np.ndarray, finger: float = 0.05) -> np.ndarray:
        q_arm = np.asarray(q_arm, dtype=np.float64).reshape(-1)
        if q_arm.shape != (len(ARM_JOINTS),):
            raise ArmInputError(f"arm vector must have {len(ARM_JOINTS)} values, got {q_arm.shape}")
        if not np.all(np.isfinite(q_arm)):
            raise ArmInputError("arm vector contains NaN or infinite values")
        q = pin.neutral(self.model)
        q[self._idx_q] = q_arm
        q[self._finger_q] = finger
        return q

    # ------------------------------------------------------------------------------------------------- FK
    def frame_pose(self, q_arm: np.ndarray, frame: str = "grasp_link", *, finger: float = 0.05) -> np.ndarray:
        """(4, 4) T_base_frame for arm vector ``q_arm`` (metres)."""
        if not self.model.existFrame(frame):
            raise ArmInputError(f"unknown frame {frame!r}")
        q = self._full_q(q_arm, finger)
        fid = self.model.getFrameId(frame)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[fid].homogeneous.copy()

    def camera_pose(self, q_arm: np.ndarray) -> np.ndarray:
        """(4, 4) T_base_cam of the centre-view optical frame ``lf_camera_optical``."""
        return self.frame_pose(q_arm, "lf_camera_optical")

    # -------------------------------------------------------------------------------------------- collision
    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Replace the scene the collision check uses (table, tray, other objects; base_link frame)."""
        obstacles = list(obstacles)
        names = [o.name for o in obstacles]
        if len(set(names)) != len(names):
            raise ArmInputError(f"obstacle names must be unique, got {names}")
        self.obstacles = obstacles
        self._rebuild_geometry()

    def attach(self, obj: Obstacle | None) -> None:
        """Attach a carried object to the gripper (``obj.T_base_obj`` is read as ``T_grasp_obj``, the shape's
        centre in ``grasp_link``); None detaches it.

        The attached shape is checked against every obstacle and against the base, torso and upper arm, not
        against the hand that holds it (fingers, palm, wrist roll link, camera).
        """
        self.attached = obj
        self._rebuild_geometry()

    def _shape(self, o: Obstacle):
        import coal

        if o.kind == "box":
            return coal.Box(*map(float, o.size))
        if o.kind == "cylinder":
            return coal.Cylinder(float(o.size[0]), float(o.size[1]))
        return coal.Sphere(float(o.size[0]))

    def _rebuild_geometry(self) -> None:
        # Rebuild the geometry model from the robot part, then append the obstacles to the universe joint and
        # the carried object to the joint that moves grasp_link.
        keep = pin.GeometryModel()
        for i, o in enumerate(self.geom_model.geometryObjects):
            if i in self._robot_geoms.values():
                keep.addGeometryObject(o)
        self.geom_model = keep
        self._obstacle_ids = {}
        for o in self.obstacles:
            go = pin.GeometryObject(f"obstacle:{o.name}", 0, 0, pin.SE3(np.asarray(o.T_base_obj)), self._shape(o))
            self._obstacle_ids[o.name] = self.geom_model.addGeometryObject(go)
        self._attached_id = None
        if self.attached is not None:
            f = self.model.frames[self.model.getFrameId("grasp_link")]
            placement = f.placement * pin.SE3(np.asarray(self.attached.T_base_obj))
            go = pin.GeometryObject(
                f"attached:{self.attached.name}", f.parentJoint, f.parentFrame, placement, self._shape(self.attached)
            )
            self._attached_id = self.geom_model.addGeometryObject(go)
        self._rebuild_pairs()

    _FIXED_LINKS = ("base_link_0", "torso_fixed_link_0")
    _DISTAL = (
        "elbow_flex_link_0",
        "forearm_roll_link_0",
        "wrist_flex_link_0",
        "wrist_roll_link_0",
        "gripper_link_0",
        "l_gripper_finger_link_0",
        "r_gripper_finger_link_0",
        "lf_camera_link_0",
    )

    #: Links that hold a carried object (never checked against it).
    _HAND = (
        "wrist_roll_link_0",
        "gripper_link_0",
        "l_gripper_finger_link_0",
        "r_gripper_finger_link_0",
        "lf_camera_link_0",
    )

    def _rebuild_pairs(self) -> None:
        self.geom_model.removeAllCollisionPairs()
        moving = [i for n, i in self._robot_geoms.items() if n not in self._FIXED_LINKS]
        for oid in self._obstacle_ids.values():
            for rid in moving:
                self.geom_model.addCollisionPair(pin.CollisionPair(rid, oid))
            if self._attached_id is not None:
                self.geom_model.addCollisionPair(pin.CollisionPair(self._attached_id, oid))
        if self._attached_id is not None:
            for n, rid in self._robot_geoms.items():
                if n not in self._HAND:
                    self.geom_model.addCollisionPair(pin.CollisionPair(rid, self._attached_id))
        if self._self_collision:
            body = [self._robot_geoms[n] for n in (*self._FIXED_LINKS, "torso_lift_link_0")]
            for d in self._DISTAL:
                for b in body:
                    self.geom_model.addCollisionPair(pin.CollisionPair(self._robot_geoms[d], b))
        self.geom_data = pin.GeometryData(self.geom_model)

    def collisions(self, q_arm: np.ndarray, *, finger: float = 0.05) -> list[tuple[str, str]]:
        """Pairs (robot link, obstacle or robot link) in contact at ``q_arm``; empty when free."""
        q = self._full_q(q_arm, finger)
        pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, q, False)
        hits = []
        for k, res in enumerate(self.geom_data.collisionResults):
            if res.isCollision():
                p = self.geom_model.collisionPairs[k]
                a = self.geom_model.geometryObjects[p.first].name
                b = self.geom_model.geometryObjects[p.second].name
                hits.append((_geometry_name(a), _geometry_name(b)))
        return hits

    def in_collision(self, q_arm: np.ndarray, *, finger: float = 0.05) -> bool:
        q = self._full_q(q_arm, finger)
        return bool(pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, q, True))

    # ------------------------------------------------------------------------------------------------- IK
    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform (8,) arm vector within limits (roll joints in [-pi, pi])."""
        lo = np.where(self.limits.continuous, -np.pi, self.limits.lower)
        hi = np.where(self.limits.continuous, np.pi, self.limits.upper)
        return rng.uniform(lo, hi)

    def solve_ik(
        self,
        T_target: np.ndarray,
        *,
        frame: str = "grasp_link",
        q_seed: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        restarts: int = 30,
        max_iterations: int = 150,
        position_tolerance_m: float = 1e-4,
        rotation_tolerance_rad: float = 1e-3,
        damping: float = 1e-4,
        check_collision: bool = True,
        finger: float = 0.05,
        solutions: int = 1,
        should_stop: Callable[[], bool] | None = None,
    ) -> IKResult:
        """Damped-least-squares IK of ``frame`` to ``T_target`` (base_link) over torso + 7 arm joints.

        The seed (the current state) is tried first, then ``restarts`` uniform random configurations. Each
        iteration takes a DLS step on the local-frame log error, integrates with Pinocchio and clips bounded
        joints to their limits. A converged solution is returned only if it is collision-free (scene obstacles
        and arm-vs-body). Roll joints of the answer are wrapped to within pi of the seed.

        With ``solutions`` > 1 up to that many valid solutions are collected and the one farthest from the
        joint limits (normalised margin, capped at 15 % of the range; ties go to the one nearest the seed) is
        returned: planners use it for goals, where a contorted solution at a limit leaves no room for the
        straight lines that follow.

        ``should_stop`` (optional) is called before every attempt; when it returns True the solve ends with
        :class:`PlanningCanceledError`.
        """
        t0 = time.perf_counter()
        T_target = check_pose(T_target, "IK target")
        if not self.model.existFrame(frame):
            raise ArmInputError(f"unknown frame {frame!r}")
        if restarts < 0 or max_iterations < 1:
            raise ArmInputError("restarts must be >= 0 and max_iterations >= 1")
        rng = np.random.default_rng(0) if rng is None else rng
        seed = None if q_seed is None else np.asarray(q_seed, dtype=np.float64).reshape(-1)
        if seed is not None:
            self._full_q(seed)  # validates length / finiteness
        fid = self.model.getFrameId(frame)
        oMdes = pin.SE3(T_target)
        lo, hi = self.limits.lower, self.limits.upper
        best_pos, best_rot, n_collide = math.inf, math.inf, 0
        collide_desc = ""
        found: list[tuple[np.ndarray, float, float, int]] = []
        ref = seed if seed is not None else np.zeros(len(ARM_JOINTS))
        for attempt in range(restarts + 1):
            check_stop(should_stop, f"IK of {frame}")
            q_arm = self.limits.clamp(seed) if attempt == 0 and seed is not None else self.random_configuration(rng)
            q = self._full_q(q_arm, finger)
            converged = False
            for _ in range(max_iterations):
                pin.framesForwardKinematics(self.model, self.data, q)
                err = pin.log6(self.data.oMf[fid].actInv(oMdes)).vector
                pos_err, rot_err = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
                if pos_err < position_tolerance_m and rot_err < rotation_tolerance_rad:
                    converged = True
                    break
                J = pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL)[:, self._idx_v]
                dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
                v = np.zeros(self.model.nv)
                v[self._idx_v] = dq
                q = pin.integrate(self.model, q, v)
                q[self._idx_q] = np.clip(q[self._idx_q], lo, hi)
            best_pos, best_rot = min(best_pos, pos_err), min(best_rot, rot_err)
            if not converged:
                continue
            q_sol = q[self._idx_q].copy()
            q_sol = wrap_near(q_sol, ref, self.limits.continuous)
            if check_collision:
                hits = self.collisions(q_sol, finger=finger)
                if hits:
                    n_collide += 1
                    collide_desc = ", ".join(f"{a}-{b}" for a, b in hits[:3])
                    continue
            found.append((q_sol, pos_err, rot_err, attempt + 1))
            if len(found) >= solutions:
                break
        dt = time.perf_counter() - t0
        if found:
            q_sol, pos_err, rot_err, n = max(found, key=lambda f: self._goal_score(f[0], ref))
            return IKResult(IKStatus.SUCCESS, q_sol, "", pos_err, rot_err, n, dt)
        if n_collide:
            return IKResult(
                IKStatus.COLLISION,
                None,
                f"{n_collide} IK solutions found for {frame} but all collide (e.g. {collide_desc})",
                best_pos,
                best_rot,
                restarts + 1,
                dt,
            )
        p = T_target[:3, 3]
        return IKResult(
            IKStatus.UNREACHABLE,
            None,
            f"{frame} target at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m not reached within limits after "
            f"{restarts + 1} attempts (best error {best_pos * 1000:.1f} mm, {math.degrees(best_rot):.2f} deg)",
            best_pos,
            best_rot,
            restarts + 1,
            dt,
        )

    def _goal_score(self, q: np.ndarray, ref: np.ndarray) -> float:
        b = ~self.limits.continuous
        lo, hi = self.limits.lower[b], self.limits.upper[b]
        u = (q[b] - lo) / (hi - lo)
        margin = float(np.min(np.minimum(u, 1.0 - u)))
        return 10.0 * min(margin, 0.15) - 0.1 * float(np.linalg.norm(q - ref))


_DEFAULT: FetchKinematics | None = None


def default_kinematics() -> FetchKinematics:
    """A process-wide FetchKinematics with the configured hand-eye extrinsics (built on first use)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = FetchKinematics()
    return _DEFAULT


def camera_pose(joint_names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
    """(4, 4) T_base_cam: the wrist light-field camera's centre-view optical frame in base_link.

    Parameters
    ----------
    joint_names, positions
        A joint state (e.g. ``sensor_msgs/JointState`` name and position); must contain the 8 arm joints
        (torso_lift_joint + 7 arm joints), other names are ignored. Metres / radians.

    Uses the hand-eye extrinsics of ``config/hand_eye.yaml`` (or the built-in default). Not thread-safe: call
    it from one thread, or build a :class:`FetchKinematics` per thread.
    """
    kin = default_kinematics()
    return kin.camera_pose(kin.arm_vector(joint_names, positions))


def joint_state_dict(joint_names: Sequence[str], positions: Sequence[float]) -> Mapping[str, float]:
    return dict(zip(joint_names, map(float, positions), strict=True))
