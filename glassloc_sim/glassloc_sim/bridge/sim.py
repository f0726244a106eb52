"""A pybullet Fetch that behaves like the robot: follows joint trajectories with position control at the physics
rate, reports joint states, and has a parallel gripper whose closing force is limited.

Frames: pybullet's world is the scene frame of :mod:`glassloc_sim.scenes` (table top at z = 0 of the table
pose); the robot's ``base_link`` sits at ``T_world_base`` (default: on the floor 0.72 m from the table centre,
facing it across its short side, so the objects are ~0.7 m and the scene's tray ~1.0 m in front of the robot).
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from glassloc_ros.arm.description import ARM_JOINTS, FINGER_JOINTS, FINGER_MAX_M, JOINTS, HandEye, fetch_urdf
from glassloc_ros.arm.trajectory import TrajectoryLimits, plan_stop
from glassloc_ros.world import load_world
from glassloc_sim.glassware import Table, Tray, make_object


class SimInputError(ValueError):
    """Bad input to the simulated robot (unknown joints, NaN, non-increasing trajectory times)."""


def _pose_matrix(pos, quat_xyzw) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(quat_xyzw)).reshape(3, 3)
    T[:3, 3] = pos
    return T


def _matrix_pose(T: np.ndarray) -> tuple[list[float], list[float]]:
    from scipy.spatial.transform import Rotation

    return list(map(float, T[:3, 3])), list(map(float, Rotation.from_matrix(T[:3, :3]).as_quat()))


#: base_link in the scene frame (config/world.yaml): table top is z = 0, so the floor is at -0.73; yaw +90 deg
#: faces +y.
DEFAULT_T_WORLD_BASE = load_world().T_world_base


@dataclass
class GripperState:
    width_m: float  # opening between the pads (2 x mean finger position)
    target_width_m: float
    force_n: float  # force limit in use (per finger)
    moving: bool


@dataclass
class _ActiveTrajectory:
    start_s: float
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    index: np.ndarray  # (8,) pybullet joint indices

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """Linear interpolation of position (velocity alongside); done when past the last time."""
        tau = t - self.start_s
        if tau >= self.times[-1]:
            return self.positions[-1], np.zeros(self.positions.shape[1]), True
        k = int(np.searchsorted(self.times, tau, side="right")) - 1
        k = max(0, min(k, len(self.times) - 2))
        s = (tau - self.times[k]) / (self.times[k + 1] - self.times[k])
        q = (1 - s) * self.positions[k] + s * self.positions[k + 1]
        v = (1 - s) * self.velocities[k] + s * self.velocities[k + 1]
        return q, v, False


class FetchSim:
    """The simulated Fetch in a pybullet world (DIRECT by default, ``gui=True`` for a window).

    Parameters
    ----------
    scene : glassloc_sim.scenes.SceneSpec or None
        Table, tray and glassware (the simulator's meshes and masses). None: an empty table and tray.
    T_world_base : (4, 4)
        Pose of base_link in the scene frame (metres).
    physics_hz : float
        Physics (and control) rate.
    """

    def __init__(
        self,
        scene=None,
        *,
        T_world_base: np.ndarray = DEFAULT_T_WORLD_BASE,
        physics_hz: float = 240.0,
        gui: bool = False,
        hand_eye: HandEye | None = None,
        finger_friction: float = 1.2,
    ) -> None:
        if not physics_hz > 0:
            raise SimInputError("physics_hz must be positive")
        self.dt = 1.0 / physics_hz
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        c = self.client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(self.dt, physicsClientId=c)
        self.T_world_base = np.asarray(T_world_base, dtype=np.float64)
        self._tmp = tempfile.TemporaryDirectory(prefix="glassloc-fetch-")
        urdf = Path(self._tmp.name) / "fetch.urdf"
        urdf.write_text(fetch_urdf(hand_eye or HandEye()))
        pos, quat = _matrix_pose(self.T_world_base)
        self.robot = p.loadURDF(
            str(urdf), pos, quat, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
        )
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self._arm_idx = np.array([self.joint_index[n] for n in ARM_JOINTS])
        self._finger_idx = np.array([self.joint_index[n] for n in FINGER_JOINTS])
        spec = {j.name: j for j in JOINTS}
        self._arm_effort = np.array([spec[n].effort for n in ARM_JOINTS])
        self._arm_vel = np.array([spec[n].velocity for n in ARM_JOINTS])
        for i in self._finger_idx:
            p.changeDynamics(self.robot, int(i), lateralFriction=finger_friction, physicsClientId=c)
        self.time_s = 0.0
        self._traj: _ActiveTrajectory | None = None
        self._hold = np.zeros(len(ARM_JOINTS))
        # A stop's limits: the URDF's velocities, the default accelerations and jerks (config/arm_executor.yaml).
        self.stop_limits = TrajectoryLimits.fetch(velocity_scale=1.0)
        self.gripper_force_n = 40.0
        self._gripper_target = FINGER_MAX_M
        self.objects: dict[str, int] = {}
        self.static_bodies: dict[str, int] = {}
        self._build_scene(scene)
        self.set_arm_positions(np.zeros(len(ARM_JOINTS)))
        self.set_gripper_width(2 * FINGER_MAX_M, reset=True)

    # ------------------------------------------------------------------------------------------------ scene
    def _static_box(self, name: str, size, T_world: np.ndarray, rgba=(0.6, 0.45, 0.3, 1)) -> int:
        c = self.client
        half = [float(s) / 2 for s in size]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba), physicsClientId=c)
        pos, quat = _matrix_pose(T_world)
        b = p.createMultiBody(0, col, vis, pos, quat, physicsClientId=c)
        p.changeDynamics(b, -1, lateralFriction=0.6, physicsClientId=c)
        self.static_bodies[name] = b
        return b

    def _build_scene(self, scene) -> None:
        """Table as a box under its top surface, tray as five boxes, glassware as dynamic convex compounds."""
        from glassloc_sim.scenes.spec import TableSpec, TraySpec

        table_spec = scene.table if scene is not None else TableSpec()
        tray_spec = scene.tray if scene is not None else TraySpec()
        table = Table(size_xy=tuple(table_spec.size_xy), height=table_spec.height)
        T_table = table_spec.pose.matrix()
        T = T_table.copy()
        T[:3, 3] = (T_table @ np.array([0, 0, -table.height / 2, 1]))[:3]
        self.table_top_T = T_table
        self.table_size = (*table.size_xy, table.height)
        self._static_box("table", (*table.size_xy, table.height), T)
        self.tray_T = None
        if tray_spec.enabled:
            tray = Tray(size=tuple(tray_spec.size))
            T_tray = tray_spec.pose.matrix()
            T_tray = T_table @ T_tray  # tray pose is on the table top (table frame)
            self.tray_T = T_tray
            for k, (size, centre) in enumerate(tray.boxes()):
                Tb = T_tray.copy()
                Tb[:3, 3] = (T_tray @ np.append(centre, 1.0))[:3]
                self._static_box(f"tray_{k}", size, Tb, rgba=(0.2, 0.2, 0.25, 1))
            self.tray_size = tuple(tray_spec.size)
        if scene is not None:
            for o in scene.objects:
                self.add_object(f"{o.name}_{o.id}", o.name, o.pose.matrix())

    def add_object(self, key: str, name: str, T_world_obj: np.ndarray) -> int:
        """Add glassware ``name`` (the simulator's mesh, mass, convex pieces) as a dynamic body."""
        if key in self.objects:
            raise SimInputError(f"object key {key!r} already used")
        pos, quat = _matrix_pose(np.asarray(T_world_obj, dtype=np.float64))
        b = make_object(name).load_into_pybullet(self.client, pos, quat)
        p.changeDynamics(b, -1, lateralFriction=0.8, physicsClientId=self.client)
        self.objects[key] = b
        return b

    def object_poses(self) -> dict[str, np.ndarray]:
        """Ground-truth ``{key: T_world_obj}`` of every dynamic object."""
        out = {}
        for k, b in self.objects.items():
            # pybullet reports the base's inertial (centre-of-mass) frame; undo the URDF inertial offset.
            pos, quat = p.getBasePositionAndOrientation(b, physicsClientId=self.client)
            info = p.getDynamicsInfo(b, -1, physicsClientId=self.client)
            T_com_link = np.linalg.inv(_pose_matrix(info[3], info[4]))
            out[k] = _pose_matrix(pos, quat) @ T_com_link
        return out

    # ------------------------------------------------------------------------------------------------ robot
    def set_arm_positions(self, q: np.ndarray) -> None:
        """Teleport the arm (initialisation only) and hold there."""
        q = self._check_q(q)
        for i, v in zip(self._arm_idx, q, strict=True):
            p.resetJointState(self.robot, int(i), float(v), 0.0, physicsClientId=self.client)
        self._hold = q.copy()
        self._traj = None

    def _check_q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (len(ARM_JOINTS),) or not np.all(np.isfinite(q)):
            raise SimInputError(f"arm positions must be {len(ARM_JOINTS)} finite values")
        return q

    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
        """names, positions, velocities, efforts of arm + finger joints."""
        names = [*ARM_JOINTS, *FINGER_JOINTS]
        idx = [*map(int, self._arm_idx), *map(int, self._finger_idx)]
        states = p.getJointStates(self.robot, idx, physicsClientId=self.client)
        pos = np.array([s[0] for s in states])
        vel = np.array([s[1] for s in states])
        eff = np.array([s[3] for s in states])
        return names, pos, vel, eff

    def arm_positions(self) -> np.ndarray:
        return self.joint_state()[1][: len(ARM_JOINTS)]

    def follow(
        self,
        times: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray | None = None,
        joint_names: tuple[str, ...] = ARM_JOINTS,
    ) -> None:
        """Start following a trajectory now (replacing any active one), as a joint trajectory controller does."""
        t = np.asarray(times, dtype=np.float64)
        P = np.asarray(positions, dtype=np.float64)
        if set(joint_names) != set(ARM_JOINTS):
            raise SimInputError(f"trajectory must name exactly the arm joints {ARM_JOINTS}, got {joint_names}")
        order = [list(joint_names).index(n) for n in ARM_JOINTS]
        if t.ndim != 1 or len(t) < 1 or P.shape != (len(t), len(ARM_JOINTS)):
            raise SimInputError(f"trajectory shapes: times {t.shape}, positions {P.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(P))) or np.any(np.diff(t) <= 0) or t[0] < 0:
            raise SimInputError("trajectory times must be finite, >= 0 and strictly increasing; positions finite")
        V = np.zeros_like(P) if velocities is None else np.asarray(velocities, dtype=np.float64)
        P, V = P[:, order], V[:, order]
        if t[0] > 0:  # start from where we are, as ros2_control does
            t = np.concatenate([[0.0], t])
            P = np.concatenate([self.arm_positions()[None], P])
            V = np.concatenate([np.zeros((1, P.shape[1])), V])
        if len(t) == 1:
            t = np.array([0.0, self.dt])
            P = np.repeat(P, 2, axis=0)
            V = np.zeros_like(P)
        self._traj = _ActiveTrajectory(self.time_s, t, P, V, self._arm_idx)

    def stop(self) -> None:
        """Stop as a joint trajectory controller does on an empty trajectory: a jerk-limited stop
        (:func:`~glassloc_ros.arm.trajectory.plan_stop`, :attr:`stop_limits`) from the state measured now, then
        hold where it ends. An arm that is not following a trajectory keeps its hold.

        The stop is planned here, where the state is current: it starts at the arm's position with the arm's
        velocity. A stop planned from an older state starts where the arm was then, and the position control
        (``positionGains`` 0.5 per step: 120 rad/s per rad of error at 240 Hz) pulls the arm back there at several
        rad/s (35 mrad of lag: 4.2 rad/s)."""
        if self._traj is None:
            return
        _, q, v, _ = self.joint_state()
        q, v = q[: len(ARM_JOINTS)], v[: len(ARM_JOINTS)]
        lim = self.stop_limits
        res = plan_stop(q, np.clip(v, -lim.velocity, lim.velocity), np.zeros(len(ARM_JOINTS)), lim)
        if not res.success or res.trajectory.duration < self.dt:  # at rest already (or no plan): hold here
            self._hold = q.copy()
            self._traj = None
            return
        st = res.trajectory
        self._traj = _ActiveTrajectory(self.time_s, st.times, st.positions, st.velocities, self._arm_idx)

    @property
    def moving(self) -> bool:
        return self._traj is not None

    def set_gripper_width(self, width_m: float, *, force_n: float | None = None, reset: bool = False) -> None:
        """Command the opening between the pads (metres) with a per-finger force limit (N)."""
        if not math.isfinite(width_m):
            raise SimInputError("gripper width must be finite")
        if force_n is not None:
            if not (math.isfinite(force_n) and force_n > 0):
                raise SimInputError("gripper force must be positive")
            self.gripper_force_n = float(min(force_n, 60.0))
        self._gripper_target = float(np.clip(width_m / 2, 0.0, FINGER_MAX_M))
        if reset:
            for i in self._finger_idx:
                p.resetJointState(self.robot, int(i), self._gripper_target, physicsClientId=self.client)

    def gripper_state(self) -> GripperState:
        states = p.getJointStates(self.robot, [int(i) for i in self._finger_idx], physicsClientId=self.client)
        w = float(sum(s[0] for s in states))
        moving = any(abs(s[1]) > 1e-3 for s in states)
        return GripperState(w, 2 * self._gripper_target, self.gripper_force_n, moving)

    # ------------------------------------------------------------------------------------------------- step
    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps, applying position control (targets from the active trajectory)."""
        c = self.client
        for _ in range(n):
            if self._traj is not None:
                q, v, done = self._traj.sample(self.time_s)
                if done:
                    self._hold = q.copy()
                    self._traj = None
            else:
                q, v = self._hold, np.zeros(len(ARM_JOINTS))
            p.setJointMotorControlArray(
                self.robot,
                [int(i) for i in self._arm_idx],
                p.POSITION_CONTROL,
                targetPositions=q.tolist(),
                targetVelocities=v.tolist(),
                forces=self._arm_effort.tolist(),
                positionGains=[0.5] * len(ARM_JOINTS),
                velocityGains=[1.0] * len(ARM_JOINTS),
                physicsClientId=c,
            )
            p.setJointMotorControlArray(
                self.robot,
                [int(i) for i in self._finger_idx],
                p.POSITION_CONTROL,
                targetPositions=[self._gripper_target] * 2,
                forces=[self.gripper_force_n] * 2,
                positionGains=[0.05] * 2,
                physicsClientId=c,
            )
            p.stepSimulation(physicsClientId=c)
            self.time_s += self.dt

    def run_until_idle(self, timeout_s: float = 60.0) -> bool:
        """Step until the trajectory has finished (True) or ``timeout_s`` of sim time passed (False)."""
        end = self.time_s + timeout_s
        while self._traj is not None and self.time_s < end:
            self.step()
        return self._traj is None

    def settle_gripper(self, timeout_s: float = 2.0) -> GripperState:
        """Step until the fingers stop moving (stalled on an object or at the target)."""
        end = self.time_s + timeout_s
        self.step(12)
        while self.time_s < end:
            self.step(6)
            if not self.gripper_state().moving:
                break
        return self.gripper_state()

    def link_pose(self, link: str) -> np.ndarray:
        """(4, 4) T_world_link of a robot link frame (pybullet's URDF link frame)."""
        st = p.getLinkState(
            self.robot, self.link_index[link], computeForwardKinematics=True, physicsClientId=self.client
        )
        return _pose_matrix(st[4], st[5])

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None
        self._tmp.cleanup()

    def __enter__(self) -> FetchSim:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
