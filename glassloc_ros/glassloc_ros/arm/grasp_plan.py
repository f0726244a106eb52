"""Grasp execution planning: pre-grasp, straight approach, close, lift, transfer, place, release, retreat.

Everything is planned and checked before the first motion: every arm stage is a Ruckig trajectory that passes
:func:`~glassloc_ros.arm.trajectory.validate_trajectory`, and every sample (at ``collision_check_dt``) is
collision-checked against the kinematics' obstacles. Straight-line stages (approach, lift, place, retreat) are
IK solutions at points along the Cartesian line, chained with through-velocities so the arm does not stop at
each point; their largest deviation from the line is measured and bounded.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from glassloc_ros.arm.description import FINGER_MAX_M
from glassloc_ros.arm.kinematics import ArmInputError, FetchKinematics, Obstacle, check_pose
from glassloc_ros.arm.trajectory import JointTrajectory, TrajectoryLimits, plan_chain, validate_trajectory


class GraspPlanStatus(enum.Enum):
    SUCCESS = "success"
    UNREACHABLE = "unreachable"
    COLLISION = "collision"
    LIMITS = "limits"


@dataclass(frozen=True)
class GraspPlanConfig:
    """Distances in metres, speeds in m/s, times in seconds."""

    pregrasp_distance_m: float = 0.10  # back off along -approach before the straight approach
    lift_height_m: float = 0.15
    retreat_distance_m: float = 0.10
    line_step_m: float = 0.02  # IK waypoint spacing along straight lines
    line_speed_mps: float = 0.08  # nominal speed through straight-line waypoints
    max_line_deviation_m: float = 0.02
    open_margin_m: float = 0.02  # open this much wider than the grasp width
    gripper_force_n: float = 40.0
    collision_check_dt: float = 0.04
    hover_height_m: float = 0.15  # free moves that collide go up by this much, across, and down
    ik_restarts: int = 30
    dt: float = 0.01

    def __post_init__(self) -> None:
        for name in ("pregrasp_distance_m", "line_step_m", "line_speed_mps", "collision_check_dt", "dt"):
            if not getattr(self, name) > 0:
                raise ArmInputError(f"{name} must be positive")


@dataclass
class Stage:
    """One step of a plan: an arm trajectory, or a gripper command (width metres, force newtons)."""

    name: str
    kind: str  # "arm" | "gripper"
    trajectory: JointTrajectory | None = None
    gripper_width_m: float = 0.0
    gripper_force_n: float = 0.0
    expect_object: bool = False  # a close that must stop on an object (else: gripper empty)


@dataclass
class GraspPlan:
    status: GraspPlanStatus
    stages: list[Stage] = field(default_factory=list)
    reason: str = ""
    failed_stage: str = ""
    max_line_deviation_m: float = 0.0

    @property
    def success(self) -> bool:
        return self.status is GraspPlanStatus.SUCCESS

    @property
    def duration_s(self) -> float:
        return sum(s.trajectory.duration for s in self.stages if s.trajectory is not None)


def _interp_poses(T0: np.ndarray, T1: np.ndarray, n: int) -> list[np.ndarray]:
    """n + 1 poses from T0 to T1: linear translation, geodesic rotation."""
    w = pin.log3(T0[:3, :3].T @ T1[:3, :3])
    out = []
    for s in np.linspace(0.0, 1.0, n + 1):
        T = np.eye(4)
        T[:3, :3] = T0[:3, :3] @ pin.exp3(s * w)
        T[:3, 3] = (1 - s) * T0[:3, 3] + s * T1[:3, 3]
        out.append(T)
    return out


class GraspPlanner:
    """Plans stages for a :class:`FetchKinematics` (its obstacles are the collision scene)."""

    def __init__(self, kin: FetchKinematics, limits: TrajectoryLimits, config: GraspPlanConfig | None = None):
        self.kin = kin
        self.limits = limits
        self.config = GraspPlanConfig() if config is None else config

    # --------------------------------------------------------------------------------------------- pieces
    def clamp_start(self, q: np.ndarray, tolerance: float = 0.01) -> np.ndarray:
        """A measured state may sit a hair outside a limit (gravity sag, encoder noise): clamp it; a state
        further out than ``tolerance`` is an error."""
        q = np.asarray(q, dtype=np.float64)
        lim = self.limits
        if np.any(q < lim.lower - tolerance) or np.any(q > lim.upper + tolerance):
            raise ArmInputError(f"current arm state {np.round(q, 3).tolist()} is outside the joint limits")
        return np.clip(q, lim.lower, lim.upper)

    def _check_collision(self, traj: JointTrajectory, finger: float) -> str:
        stride = max(1, round(self.config.collision_check_dt / self.config.dt))
        idx = [*list(range(0, len(traj), stride)), len(traj) - 1]
        for i in idx:
            hits = self.kin.collisions(traj.positions[i], finger=finger)
            if hits:
                return f"t = {traj.times[i]:.2f} s: " + ", ".join(f"{a}-{b}" for a, b in hits[:3])
        return ""

    def _finish(self, name: str, res, finger: float) -> tuple[Stage | None, GraspPlan | None]:
        if not res.success:
            return None, GraspPlan(GraspPlanStatus.LIMITS, reason=f"{name}: {res.reason}", failed_stage=name)
        rep = validate_trajectory(res.trajectory, self.limits)
        if not rep.ok:
            return None, GraspPlan(GraspPlanStatus.LIMITS, reason=f"{name}: {rep.reason}", failed_stage=name)
        hit = self._check_collision(res.trajectory, finger)
        if hit:
            return None, GraspPlan(GraspPlanStatus.COLLISION, reason=f"{name}: collision at {hit}", failed_stage=name)
        return Stage(name, "arm", res.trajectory), None

    def move_to(
        self, name: str, q_start: np.ndarray, T_goal: np.ndarray, *, frame: str, finger: float, rng=None
    ) -> tuple[Stage | None, np.ndarray | None, GraspPlan | None]:
        """Collision-free move of ``frame`` to ``T_goal``: a joint-space Ruckig move, else via hover poses.

        First a direct joint-space move to an IK solution (seeded at ``q_start``, restarts); if its path
        collides, the move goes up to ``hover_height_m`` above both ends: straight up, joint move across,
        straight down. Returns (stage, final q, failure).
        """
        q_start = self.clamp_start(q_start)
        ik = self.kin.solve_ik(
            T_goal, frame=frame, q_seed=q_start, rng=rng, restarts=self.config.ik_restarts, finger=finger
        )
        if not ik.success:
            status = GraspPlanStatus.COLLISION if ik.status.value == "collision" else GraspPlanStatus.UNREACHABLE
            return None, None, GraspPlan(status, reason=f"{name}: {ik.reason}", failed_stage=name)
        res = plan_chain([q_start, ik.q], self.limits, dt=self.config.dt)
        stage, fail = self._finish(name, res, finger)
        if fail is None or fail.status is not GraspPlanStatus.COLLISION:
            return stage, ik.q, fail
        # Via hover poses above the start and the goal.
        h = self.config.hover_height_m
        T_start = self.kin.frame_pose(q_start, frame, finger=finger)
        T_up = T_start.copy()
        T_up[2, 3] = max(T_up[2, 3], T_goal[2, 3]) + h
        T_above = T_goal.copy()
        T_above[2, 3] = T_up[2, 3]
        # (a) joint move to above the goal, then straight down.
        ik_a = self.kin.solve_ik(T_above, frame=frame, q_seed=q_start, rng=rng, restarts=self.config.ik_restarts)
        if ik_a.success:
            across, f_a = self._finish(f"{name} (to hover)", plan_chain([q_start, ik_a.q], self.limits), finger)
            if f_a is None:
                down, q_d, f_d, _ = self.line_to(f"{name} (down)", ik_a.q, T_goal, frame=frame, finger=finger)
                if f_d is None:
                    return Stage(name, "arm", across.trajectory.then(down.trajectory)), q_d, None
        # (b) straight up, across, straight down.
        up, q1, f1, _ = self.line_to(f"{name} (up)", q_start, T_up, frame=frame, finger=finger)
        if f1:
            return None, None, fail
        # Across at hover height: a Cartesian line keeps the arm near the workspace; else a joint move.
        across, q2, f2, _ = self.line_to(f"{name} (across)", q1, T_above, frame=frame, finger=finger)
        if f2:
            ik2 = self.kin.solve_ik(T_above, frame=frame, q_seed=q1, rng=rng, restarts=self.config.ik_restarts)
            if not ik2.success:
                return None, None, f2
            q2 = ik2.q
            across, f2 = self._finish(f"{name} (across)", plan_chain([q1, q2], self.limits, dt=self.config.dt), finger)
            if f2:
                return None, None, f2
        down, q3, f3, _ = self.line_to(f"{name} (down)", q2, T_goal, frame=frame, finger=finger)
        if f3:
            return None, None, f3
        traj = up.trajectory.then(across.trajectory).then(down.trajectory)
        return Stage(name, "arm", traj), q3, None

    def line_to(
        self, name: str, q_start: np.ndarray, T_goal: np.ndarray, *, frame: str, finger: float
    ) -> tuple[Stage | None, np.ndarray | None, GraspPlan | None, float]:
        """Straight Cartesian line of ``frame`` from its current pose to ``T_goal``."""
        cfg = self.config
        T0 = self.kin.frame_pose(q_start, frame, finger=finger)
        dist = float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3]))
        n = max(1, math.ceil(dist / cfg.line_step_m))
        poses = _interp_poses(T0, T_goal, n)
        qs = [np.asarray(q_start, dtype=np.float64)]
        for k, T in enumerate(poses[1:], start=1):
            ik = self.kin.solve_ik(T, frame=frame, q_seed=qs[-1], restarts=0, check_collision=False, finger=finger)
            if not ik.success or np.max(np.abs(ik.q - qs[-1])) > 0.5:
                why = ik.reason if not ik.success else "the arm would flip configuration"
                return (
                    None,
                    None,
                    GraspPlan(
                        GraspPlanStatus.UNREACHABLE, reason=f"{name}: line point {k}/{n}: {why}", failed_stage=name
                    ),
                    0.0,
                )
            qs.append(ik.q)
        Q = np.array(qs)
        step_t = (dist / n) / cfg.line_speed_mps
        V = np.zeros_like(Q)
        V[1:-1] = (Q[2:] - Q[:-2]) / (2 * step_t)
        V = np.clip(V, -0.8 * self.limits.velocity, 0.8 * self.limits.velocity)
        # No through-velocity where a joint reverses, or where it could not stop before its position limit
        # (Ruckig's community version has no position limits, so an overshoot past a limit must be prevented).
        fwd, bwd = np.zeros_like(Q), np.zeros_like(Q)
        fwd[1:-1], bwd[1:-1] = Q[2:] - Q[1:-1], Q[1:-1] - Q[:-2]
        room = np.where(V > 0, self.limits.upper - Q, Q - self.limits.lower)
        stop = V**2 / (2 * self.limits.acceleration) * 2.0 + 1e-3
        V[(fwd * bwd <= 0) | (room < stop)] = 0.0
        res = plan_chain(Q, self.limits, waypoint_velocities=V, dt=cfg.dt)
        if res.success and not validate_trajectory(res.trajectory, self.limits).ok:
            res = plan_chain(Q, self.limits, dt=cfg.dt)  # stop at every waypoint: slower but never overshoots
        stage, fail = self._finish(name, res, finger)
        if fail is not None:
            return None, None, fail, 0.0
        # Deviation of the frame origin from the straight segment.
        p0, p1 = T0[:3, 3], T_goal[:3, 3]
        d = p1 - p0
        L2 = max(float(d @ d), 1e-12)
        dev = 0.0
        for q in stage.trajectory.positions[:: max(1, len(stage.trajectory) // 50)]:
            p = self.kin.frame_pose(q, frame, finger=finger)[:3, 3]
            s = np.clip((p - p0) @ d / L2, 0.0, 1.0)
            dev = max(dev, float(np.linalg.norm(p - (p0 + s * d))))
        if dev > cfg.max_line_deviation_m:
            return (
                None,
                None,
                GraspPlan(
                    GraspPlanStatus.LIMITS,
                    reason=f"{name}: straight line deviates {dev * 1000:.1f} mm "
                    f"(> {cfg.max_line_deviation_m * 1000:.0f})",
                    failed_stage=name,
                ),
                dev,
            )
        return stage, Q[-1], None, dev

    # ---------------------------------------------------------------------------------------------- plans
    def plan_pick_place(
        self,
        q_current: np.ndarray,
        T_base_grasp: np.ndarray,
        T_base_place: np.ndarray,
        *,
        width_m: float,
        rng: np.random.Generator | None = None,
        target: Obstacle | None = None,
    ) -> GraspPlan:
        """Full pick-and-place plan for a ``grasp_link`` pose and a release pose (both base_link).

        Stages: open, pregrasp, approach, close, lift, transfer, place, release, retreat. A parallel-jaw grasp
        is symmetric under a half turn about its approach axis; when the grasp as given fails, the flipped one
        (and the correspondingly flipped release pose) is tried, and the first failure is reported if both do.
        """
        first = self._plan_pick_place(q_current, T_base_grasp, T_base_place, width_m=width_m, rng=rng, target=target)
        if first.success:
            return first
        flip = np.diag([1.0, -1.0, -1.0, 1.0])
        second = self._plan_pick_place(q_current, T_base_grasp @ flip, T_base_place @ flip, width_m=width_m, rng=rng)
        if second.success:
            return second
        first.reason = f"{first.reason}; flipped grasp: {second.reason}"
        return first

    def _plan_pick_place(
        self,
        q_current: np.ndarray,
        T_base_grasp: np.ndarray,
        T_base_place: np.ndarray,
        *,
        width_m: float,
        rng: np.random.Generator | None = None,
        target: Obstacle | None = None,
    ) -> GraspPlan:
        """One orientation of :meth:`plan_pick_place`. ``target`` (the object to pick, if known) is an obstacle
        for the move to the pre-grasp only; the approach and everything after may touch it."""
        scene = list(self.kin.obstacles)
        try:
            if target is not None:
                self.kin.set_obstacles([*scene, target])
            return self._plan_stages(q_current, T_base_grasp, T_base_place, width_m=width_m, rng=rng, scene=scene)
        finally:
            self.kin.set_obstacles(scene)

    def _plan_stages(self, q_current, T_base_grasp, T_base_place, *, width_m, rng, scene) -> GraspPlan:
        q_current = self.clamp_start(q_current)
        T_base_grasp = check_pose(T_base_grasp, "grasp pose")
        T_base_place = check_pose(T_base_place, "place pose")
        if not (math.isfinite(width_m) and 0 < width_m <= 2 * FINGER_MAX_M):
            raise ArmInputError(f"grasp width must be in (0, {2 * FINGER_MAX_M}] m, got {width_m}")
        cfg = self.config
        open_w = min(width_m + cfg.open_margin_m, 2 * FINGER_MAX_M)
        f_open = open_w / 2
        f_closed = width_m / 2 * 0.8
        approach = T_base_grasp[:3, 0]
        T_pre = T_base_grasp.copy()
        T_pre[:3, 3] -= cfg.pregrasp_distance_m * approach
        T_lift = T_base_grasp.copy()
        T_lift[2, 3] += cfg.lift_height_m
        T_preplace = T_base_place.copy()
        T_preplace[2, 3] += cfg.lift_height_m
        T_retreat = T_base_place.copy()
        T_retreat[:3, 3] -= cfg.retreat_distance_m * T_base_place[:3, 0]

        stages: list[Stage] = [Stage("open", "gripper", gripper_width_m=open_w, gripper_force_n=cfg.gripper_force_n)]
        dev_max = 0.0
        stage, q, fail = self.move_to("pregrasp", q_current, T_pre, frame="grasp_link", finger=f_open, rng=rng)
        if fail:
            return fail
        stages.append(stage)
        self.kin.set_obstacles(scene)  # from here on the fingers may touch the target
        for name, T_goal, finger, before in (
            ("approach", T_base_grasp, f_open, None),
            ("lift", T_lift, f_closed, "close"),
        ):
            if before == "close":
                stages.append(
                    Stage(
                        "close", "gripper", gripper_width_m=0.0, gripper_force_n=cfg.gripper_force_n, expect_object=True
                    )
                )
            stage, q, fail, dev = self.line_to(name, q, T_goal, frame="grasp_link", finger=finger)
            if fail:
                return fail
            stages.append(stage)
            dev_max = max(dev_max, dev)
        stage, q, fail = self.move_to("transfer", q, T_preplace, frame="grasp_link", finger=f_closed, rng=rng)
        if fail:
            return fail
        stages.append(stage)
        stage, q, fail, dev = self.line_to("place", q, T_base_place, frame="grasp_link", finger=f_closed)
        if fail:
            return fail
        stages.append(stage)
        dev_max = max(dev_max, dev)
        stages.append(Stage("release", "gripper", gripper_width_m=open_w, gripper_force_n=cfg.gripper_force_n))
        stage, q, fail, dev = self.line_to("retreat", q, T_retreat, frame="grasp_link", finger=f_open)
        if fail:
            return fail
        stages.append(stage)
        return GraspPlan(GraspPlanStatus.SUCCESS, stages, max_line_deviation_m=max(dev_max, dev))
