"""Grasp execution planning: pre-grasp, straight approach, close, lift, transfer, place, release, retreat.

Everything is planned and checked before the first motion: every arm stage is a Ruckig trajectory that passes
:func:`~glassloc_ros.arm.trajectory.validate_trajectory`, and every sample (at ``collision_check_dt``) is
collision-checked against the kinematics' obstacles. Straight-line stages (approach, lift, place, retreat) are
IK solutions at points along the Cartesian line, chained with through-velocities so the arm does not stop at
each point; their largest deviation from the line is measured and bounded.

Planning can be stopped: :meth:`GraspPlanner.plan_pick_place` and :meth:`GraspPlanner.move_to` take a
``should_stop`` callable, checked before every IK attempt, place candidate, line point, via point and collision
sample; when it returns True the call ends with :class:`~glassloc_ros.arm.kinematics.PlanningCanceledError`
(within one IK attempt: milliseconds) and the kinematics' scene is restored.
"""

from __future__ import annotations

import contextlib
import enum
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from glassloc_ros.arm.description import FINGER_MAX_M
from glassloc_ros.arm.kinematics import (
    ArmInputError,
    FetchKinematics,
    Obstacle,
    check_pose,
    check_stop,
    wrap_near,
)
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
    fallback_lift_heights_m: tuple[float, ...] = (0.10, 0.06)  # when the straight lift runs into a limit
    retreat_distance_m: float = 0.10
    clear_height_m: float = 0.10  # after the retreat, straight up by this much (skipped if out of reach)
    line_step_m: float = 0.02  # IK waypoint spacing along straight lines
    line_seed_jitters: int = 6  # extra seeds (jittered 0.15 rad) per line point when the seeded IK stalls
    max_line_jump_rad: float = 0.5  # largest joint change between line points (no configuration flips)
    line_speed_mps: float = 0.08  # nominal speed through straight-line waypoints
    max_line_deviation_m: float = 0.02
    open_margin_m: float = 0.02  # open this much wider than the grasp width
    release_width_m: float = 0.09  # opening at release: wide (a tapered cup is not dragged), not fully open
    # (at 0.1 m the short cup was knocked over in the tray)
    gripper_force_n: float = 40.0
    collision_check_dt: float = 0.04
    hover_height_m: float = 0.15  # last resort for colliding free moves: up by this much, across, and down
    hover_heights_m: tuple[float, ...] = (0.08, 0.16)  # colliding free moves: via this far above the goal
    goal_ik_solutions: int = 4  # IK solutions compared for a free move's goal (the one farthest from limits)
    random_vias: int = 24  # then via this many random joint-space points around the midpoint
    carried_bottom_trim_m: float = 0.004  # carried object's model starts this far above its bottom (see below)
    ik_restarts: int = 30
    place_screen_restarts: int = 10  # IK restarts of the quick reachability screen of each place candidate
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
        self._should_stop: Callable[[], bool] | None = None

    @contextlib.contextmanager
    def stoppable(self, should_stop: Callable[[], bool] | None) -> Iterator[None]:
        """Check ``should_stop`` (if given) throughout the planning inside the ``with`` block."""
        if should_stop is None:
            yield
            return
        saved, self._should_stop = self._should_stop, should_stop
        try:
            yield
        finally:
            self._should_stop = saved

    def _stop(self, where: str) -> None:
        check_stop(self._should_stop, where)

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
            self._stop("a collision check")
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

    def _fail(self, status: GraspPlanStatus, name: str, why: str) -> GraspPlan:
        return GraspPlan(status, reason=f"{name}: {why}", failed_stage=name)

    def move_to(
        self,
        name: str,
        q_start: np.ndarray,
        T_goal: np.ndarray,
        *,
        frame: str,
        finger: float,
        rng=None,
        should_stop: Callable[[], bool] | None = None,
    ) -> tuple[Stage | None, np.ndarray | None, GraspPlan | None]:
        """Collision-free move of ``frame`` to ``T_goal`` (:meth:`_move_to`); ``should_stop``: see the module
        docstring (:class:`~glassloc_ros.arm.kinematics.PlanningCanceledError`)."""
        with self.stoppable(should_stop):
            return self._move_to(name, q_start, T_goal, frame=frame, finger=finger, rng=rng)

    def _move_to(
        self, name: str, q_start: np.ndarray, T_goal: np.ndarray, *, frame: str, finger: float, rng=None
    ) -> tuple[Stage | None, np.ndarray | None, GraspPlan | None]:
        """Collision-free move of ``frame`` to ``T_goal``: a joint-space Ruckig move, else via hover poses.

        Tried in order, each fully validated and collision-checked:

        1. a direct joint-space move to an IK solution (seeded at ``q_start``, random restarts);
        2. a joint move to a pose ``h`` (each of ``hover_heights_m``) straight above the goal, then straight
           down; the line is solved backwards from the goal solution, so it ends exactly there; else the same
           via poses as joint-space waypoints, then ``random_vias`` random joint-space waypoints (torso up);
        3. straight up from the start to ``hover_height_m`` above both ends, across, straight down.

        Returns (stage, final q, failure); the failure of the direct move is reported, with the others'.
        """
        q_start = self.clamp_start(q_start)
        ik = self.kin.solve_ik(
            T_goal, frame=frame, q_seed=q_start, rng=rng, restarts=self.config.ik_restarts, finger=finger,
            solutions=self.config.goal_ik_solutions, should_stop=self._should_stop,
        )  # fmt: skip
        if not ik.success:
            status = GraspPlanStatus.COLLISION if ik.status.value == "collision" else GraspPlanStatus.UNREACHABLE
            return None, None, GraspPlan(status, reason=f"{name}: {ik.reason}", failed_stage=name)
        res = plan_chain([q_start, ik.q], self.limits, dt=self.config.dt)
        stage, fail = self._finish(name, res, finger)
        if fail is None or fail.status is not GraspPlanStatus.COLLISION:
            return stage, ik.q, fail
        notes = []
        # (2) joint move to above the goal, then straight down to the goal solution.
        for h in self.config.hover_heights_m:
            T_above = T_goal.copy()
            T_above[2, 3] += h
            Q, f_q = self.line_into(f"{name} (down {h * 100:.0f} cm)", ik.q, T_above, frame=frame, finger=finger)
            if f_q is not None:
                notes.append(f_q.reason)
                continue
            across, f_a = self._finish(
                f"{name} (to {h * 100:.0f} cm above)", plan_chain([q_start, Q[0]], self.limits, dt=self.config.dt),
                finger,
            )  # fmt: skip
            if f_a is not None:
                notes.append(f_a.reason)
                continue
            down, f_d, _ = self._line_stage(f"{name} (down)", Q, T_above, T_goal, frame=frame, finger=finger)
            if f_d is not None:
                notes.append(f_d.reason)
                continue
            return Stage(name, "arm", across.trajectory.then(down.trajectory)), Q[-1], None
        # (2b) joint-space via points: IK solutions above the goal, then random configurations around the
        # midpoint (torso up); each move start -> via -> goal is a chain of two Ruckig segments.
        vias = []
        for h in self.config.hover_heights_m:
            T_above = T_goal.copy()
            T_above[2, 3] += h
            ik_v = self.kin.solve_ik(
                T_above, frame=frame, q_seed=ik.q, rng=rng, restarts=5, finger=finger, should_stop=self._should_stop
            )
            if ik_v.success:
                vias.append(ik_v.q)
        jitter = np.random.default_rng(0) if rng is None else rng
        mid = 0.5 * (q_start + ik.q)
        for _ in range(self.config.random_vias):
            v = self.kin.limits.clamp(mid + jitter.normal(0.0, 0.5, mid.shape))
            v[0] = self.kin.limits.upper[0]
            vias.append(v)
        for q_via in vias:
            self._stop(f"{name} (via points)")
            if self.kin.in_collision(q_via, finger=finger):
                continue
            res = plan_chain([q_start, q_via, ik.q], self.limits, dt=self.config.dt)
            stage, f_v = self._finish(f"{name} (via)", res, finger)
            if f_v is None:
                return Stage(name, "arm", stage.trajectory), ik.q, None
        notes.append(f"{len(vias)} joint-space via points: all collide")
        # (3) straight up, across at hover height, straight down.
        h = self.config.hover_height_m
        T_start = self.kin.frame_pose(q_start, frame, finger=finger)
        T_up = T_start.copy()
        T_up[2, 3] = max(T_up[2, 3], T_goal[2, 3]) + h
        T_above = T_goal.copy()
        T_above[2, 3] = T_up[2, 3]
        up, q1, f1, _ = self.line_to(f"{name} (up)", q_start, T_up, frame=frame, finger=finger)
        if f1:
            fail.reason = "; ".join([fail.reason, *notes, f1.reason])
            return None, None, fail
        # Across at hover height: a Cartesian line keeps the arm near the workspace; else a joint move.
        across, q2, f2, _ = self.line_to(f"{name} (across)", q1, T_above, frame=frame, finger=finger)
        if f2:
            ik2 = self.kin.solve_ik(
                T_above, frame=frame, q_seed=q1, rng=rng, restarts=self.config.ik_restarts,
                should_stop=self._should_stop,
            )  # fmt: skip
            if not ik2.success:
                fail.reason = "; ".join([fail.reason, *notes, f2.reason])
                return None, None, fail
            q2 = ik2.q
            across, f2 = self._finish(f"{name} (across)", plan_chain([q1, q2], self.limits, dt=self.config.dt), finger)
            if f2:
                fail.reason = "; ".join([fail.reason, *notes, f2.reason])
                return None, None, fail
        down, q3, f3, _ = self.line_to(f"{name} (down)", q2, T_goal, frame=frame, finger=finger)
        if f3:
            fail.reason = "; ".join([fail.reason, *notes, f3.reason])
            return None, None, fail
        traj = up.trajectory.then(across.trajectory).then(down.trajectory)
        return Stage(name, "arm", traj), q3, None

    def _line_waypoints(
        self, name: str, q_start: np.ndarray, T_goal: np.ndarray, *, frame: str, finger: float
    ) -> tuple[np.ndarray | None, GraspPlan | None]:
        """(n + 1, 8) IK solutions along the straight line from ``q_start``'s pose to ``T_goal``, each seeded
        with the previous one (no restarts: a continuous path, no configuration flips)."""
        T0 = self.kin.frame_pose(q_start, frame, finger=finger)
        dist = float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3]))
        n = max(1, math.ceil(dist / self.config.line_step_m))
        qs = [np.asarray(q_start, dtype=np.float64)]
        rng = np.random.default_rng(0)
        for k, T in enumerate(_interp_poses(T0, T_goal, n)[1:], start=1):
            self._stop(f"{name} (line point {k}/{n})")
            # Seeded at the previous point; DLS with clipped limits can stall against a limit, so a few seeds
            # jittered around the previous point are tried before giving up (still no jumps: <= max_line_jump).
            for attempt in range(1 + self.config.line_seed_jitters):
                seed = qs[-1] if attempt == 0 else qs[-1] + rng.normal(0.0, 0.15, qs[-1].shape)
                seed = self.kin.limits.clamp(seed)
                ik = self.kin.solve_ik(T, frame=frame, q_seed=seed, restarts=0, check_collision=False, finger=finger)
                if ik.success:
                    ik.q = wrap_near(ik.q, qs[-1], self.kin.limits.continuous)
                    if np.max(np.abs(ik.q - qs[-1])) <= self.config.max_line_jump_rad:
                        break
            else:
                why = ik.reason if not ik.success else "the arm would flip configuration"
                return None, self._fail(GraspPlanStatus.UNREACHABLE, name, f"line point {k}/{n}: {why}")
            qs.append(ik.q)
        return np.array(qs), None

    def line_to(
        self, name: str, q_start: np.ndarray, T_goal: np.ndarray, *, frame: str, finger: float
    ) -> tuple[Stage | None, np.ndarray | None, GraspPlan | None, float]:
        """Straight Cartesian line of ``frame`` from its current pose to ``T_goal``."""
        T0 = self.kin.frame_pose(q_start, frame, finger=finger)
        Q, fail = self._line_waypoints(name, q_start, T_goal, frame=frame, finger=finger)
        if fail is not None:
            return None, None, fail, 0.0
        stage, fail, dev = self._line_stage(name, Q, T0, T_goal, frame=frame, finger=finger)
        if fail is not None:
            return None, None, fail, dev
        return stage, Q[-1], None, dev

    def line_into(
        self, name: str, q_goal: np.ndarray, T_from: np.ndarray, *, frame: str, finger: float
    ) -> tuple[np.ndarray | None, GraspPlan | None]:
        """Waypoints of a straight line from ``T_from`` that ends exactly at the configuration ``q_goal``
        (solved backwards from ``q_goal``); (n + 1, 8) from the ``T_from`` end."""
        Q, fail = self._line_waypoints(name, q_goal, T_from, frame=frame, finger=finger)
        return (None, fail) if fail is not None else (Q[::-1], None)

    def _line_stage(
        self, name: str, Q: np.ndarray, T0: np.ndarray, T_goal: np.ndarray, *, frame: str, finger: float
    ) -> tuple[Stage | None, GraspPlan | None, float]:
        """Chain line waypoints ``Q`` with through-velocities; validate, collision-check, measure deviation."""
        cfg = self.config
        n = len(Q) - 1
        dist = float(np.linalg.norm(T_goal[:3, 3] - T0[:3, 3]))
        step_t = max(dist / n, 1e-4) / cfg.line_speed_mps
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
            return None, fail, 0.0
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
            why = f"straight line deviates {dev * 1000:.1f} mm (> {cfg.max_line_deviation_m * 1000:.0f})"
            return None, self._fail(GraspPlanStatus.LIMITS, name, why), dev
        return stage, None, dev

    # ---------------------------------------------------------------------------------------------- plans
    def carried_model(self, target: Obstacle, T_base_grasp: np.ndarray) -> Obstacle:
        """The target as a carried object in ``grasp_link`` (for :meth:`FetchKinematics.attach`).

        Its bottom is trimmed by ``carried_bottom_trim_m`` so that its resting contact with the support at
        lift-off is not a collision (the lift is a straight vertical line away from the support); everything
        else of the shape is kept.
        """
        T = np.linalg.inv(T_base_grasp) @ np.asarray(target.T_base_obj)
        trim = self.config.carried_bottom_trim_m
        if target.kind == "sphere" or trim <= 0:
            return Obstacle(f"carried_{target.name}", target.kind, target.size, T)
        axis = 2  # cylinders along their z; boxes: trim along the shape's axis closest to world vertical
        if target.kind == "box":
            axis = int(np.argmax(np.abs(np.asarray(target.T_base_obj)[2, :3])))
        size = list(target.size)
        k = 1 if target.kind == "cylinder" else axis
        if size[k] <= 2 * trim:
            return Obstacle(f"carried_{target.name}", target.kind, target.size, T)
        size[k] -= trim
        up = np.asarray(target.T_base_obj)[:3, axis] * np.sign(np.asarray(target.T_base_obj)[2, axis] or 1.0)
        T_obj = np.asarray(target.T_base_obj).copy()
        T_obj[:3, 3] += up * trim / 2
        return Obstacle(f"carried_{target.name}", target.kind, tuple(size), np.linalg.inv(T_base_grasp) @ T_obj)

    def plan_pick_place(
        self,
        q_current: np.ndarray,
        T_base_grasp: np.ndarray,
        T_base_place: np.ndarray | Sequence[np.ndarray],
        *,
        width_m: float,
        rng: np.random.Generator | None = None,
        target: Obstacle | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> GraspPlan:
        """Full pick-and-place plan for a ``grasp_link`` pose and release pose(s) (all base_link).

        Stages: open, pregrasp, approach, close, lift, transfer, place, release, retreat.

        ``T_base_place`` is one (4, 4) release pose or a sequence of candidates in order of preference (e.g.
        :func:`glassloc_ros.arm.place.tray_place_candidates`); the first that plans is used. ``target`` (the
        object to pick, base_link, if known) is an obstacle for the move to the pre-grasp and is carried by the
        gripper (attached to the collision model) from the lift to the release. A parallel-jaw grasp is
        symmetric under a half turn about its approach axis; when the grasp as given fails, the flipped one (and
        correspondingly flipped release poses) is tried, and both failures are reported if both fail.

        ``should_stop``: see the module docstring; a stop raises
        :class:`~glassloc_ros.arm.kinematics.PlanningCanceledError`.
        """
        with self.stoppable(should_stop):
            return self._plan_both(q_current, T_base_grasp, T_base_place, width_m=width_m, rng=rng, target=target)

    def _plan_both(self, q_current, T_base_grasp, T_base_place, *, width_m, rng, target) -> GraspPlan:
        """:meth:`plan_pick_place` as given, then flipped."""
        places = [np.asarray(T_base_place, dtype=np.float64)] if np.ndim(T_base_place) == 2 else list(T_base_place)
        if not places:
            raise ArmInputError("at least one place pose is needed")
        places = [check_pose(P, "place pose") for P in places]
        first = self._plan_pick_place(q_current, T_base_grasp, places, width_m=width_m, rng=rng, target=target)
        if first.success:
            return first
        flip = np.diag([1.0, -1.0, -1.0, 1.0])
        second = self._plan_pick_place(
            q_current, T_base_grasp @ flip, [P @ flip for P in places], width_m=width_m, rng=rng, target=target
        )
        if second.success:
            return second
        first.reason = f"{first.reason}; flipped grasp: {second.reason}"
        return first

    def _plan_pick_place(self, q_current, T_base_grasp, places, *, width_m, rng, target) -> GraspPlan:
        """One orientation of :meth:`plan_pick_place`; restores the kinematics' scene afterwards."""
        scene = list(self.kin.obstacles)
        attached = self.kin.attached
        try:
            return self._plan_stages(q_current, T_base_grasp, places, width_m=width_m, rng=rng, target=target)
        finally:
            self.kin.set_obstacles(scene)
            self.kin.attach(attached)

    def _plan_stages(self, q_current, T_base_grasp, places, *, width_m, rng, target) -> GraspPlan:
        q_current = self.clamp_start(q_current)
        T_base_grasp = check_pose(T_base_grasp, "grasp pose")
        if not (math.isfinite(width_m) and 0 < width_m <= 2 * FINGER_MAX_M):
            raise ArmInputError(f"grasp width must be in (0, {2 * FINGER_MAX_M}] m, got {width_m}")
        cfg = self.config
        scene = list(self.kin.obstacles)
        open_w = min(width_m + cfg.open_margin_m, 2 * FINGER_MAX_M)
        f_open = open_w / 2
        f_closed = width_m / 2 * 0.8
        approach = T_base_grasp[:3, 0]
        T_pre = T_base_grasp.copy()
        T_pre[:3, 3] -= cfg.pregrasp_distance_m * approach

        stages: list[Stage] = [Stage("open", "gripper", gripper_width_m=open_w, gripper_force_n=cfg.gripper_force_n)]
        dev_max = 0.0
        self.kin.attach(None)
        if target is not None:  # the target is an obstacle until the fingers go around it
            self.kin.set_obstacles([*scene, target])
        stage, q, fail = self.move_to("pregrasp", q_current, T_pre, frame="grasp_link", finger=f_open, rng=rng)
        if fail:
            return fail
        stages.append(stage)
        self.kin.set_obstacles(scene)  # from here on the fingers may touch the target
        stage, q, fail, dev = self.line_to("approach", q, T_base_grasp, frame="grasp_link", finger=f_open)
        if fail:
            return fail
        stages.append(stage)
        dev_max = max(dev_max, dev)
        stages.append(
            Stage("close", "gripper", gripper_width_m=0.0, gripper_force_n=cfg.gripper_force_n, expect_object=True)
        )
        if target is not None:
            self.kin.attach(self.carried_model(target, T_base_grasp))
        for h in (cfg.lift_height_m, *cfg.fallback_lift_heights_m):  # lower lifts if the first is out of reach
            T_lift = T_base_grasp.copy()
            T_lift[2, 3] += h
            stage, q_l, fail, dev = self.line_to("lift", q, T_lift, frame="grasp_link", finger=f_closed)
            if not fail:
                break
        if fail:
            return fail
        q = q_l
        stages.append(stage)
        dev_max = max(dev_max, dev)
        q_lifted = q
        fails = []
        for k, T_place in enumerate(places):
            self._stop(f"place candidate {k + 1}/{len(places)}")
            tail = self._plan_place(q_lifted, T_place, f_open=f_open, f_closed=f_closed, open_w=open_w, rng=rng)
            if isinstance(tail, GraspPlan):
                fails.append(tail)
                continue
            self.kin.attach(None)
            place_stages, dev = tail
            return GraspPlan(
                GraspPlanStatus.SUCCESS,
                [*stages, *place_stages],
                reason=f"place candidate {k + 1}/{len(places)}",
                max_line_deviation_m=max(dev_max, dev),
            )
        worst = fails[0]
        if len(fails) > 1:
            worst.reason = f"all {len(fails)} place poses failed, first: {worst.reason}; last: {fails[-1].reason}"
        return worst

    def _plan_place(self, q, T_base_place, *, f_open, f_closed, open_w, rng) -> tuple[list[Stage], float] | GraspPlan:
        """Transfer (carrying whatever is attached), straight place, release, straight retreat."""
        cfg = self.config
        T_preplace = T_base_place.copy()
        T_preplace[2, 3] += cfg.lift_height_m
        T_retreat = T_base_place.copy()
        T_retreat[:3, 3] -= cfg.retreat_distance_m * T_base_place[:3, 0]
        carried = self.kin.attached
        try:
            # Cheap reachability screen of the release pose before planning the transfer.
            ik = self.kin.solve_ik(
                T_base_place, q_seed=q, rng=rng, restarts=cfg.place_screen_restarts, finger=f_closed,
                should_stop=self._should_stop,
            )  # fmt: skip
            if not ik.success:
                st = GraspPlanStatus.COLLISION if ik.status.value == "collision" else GraspPlanStatus.UNREACHABLE
                return self._fail(st, "place", ik.reason)
            s_transfer, q, fail = self.move_to("transfer", q, T_preplace, frame="grasp_link", finger=f_closed, rng=rng)
            if fail:
                return fail
            s_place, q, fail, dev = self.line_to("place", q, T_base_place, frame="grasp_link", finger=f_closed)
            if fail:
                return fail
            self.kin.attach(None)  # released: the object stays where it was put
            f_release = cfg.release_width_m / 2  # open wide: a tapered object is not dragged along
            s_retreat, q, fail, dev2 = self.line_to("retreat", q, T_retreat, frame="grasp_link", finger=f_release)
            if fail:
                return fail
            if cfg.clear_height_m > 0:  # then straight up, so the next move starts clear of what was placed
                T_clear = T_retreat.copy()
                T_clear[2, 3] += cfg.clear_height_m
                s_up, _, f_up, dev3 = self.line_to("retreat", q, T_clear, frame="grasp_link", finger=f_release)
                if f_up is None:
                    s_retreat = Stage("retreat", "arm", s_retreat.trajectory.then(s_up.trajectory))
                    dev2 = max(dev2, dev3)
        finally:
            self.kin.attach(carried)
        release = Stage("release", "gripper", gripper_width_m=cfg.release_width_m, gripper_force_n=cfg.gripper_force_n)
        return [s_transfer, s_place, release, s_retreat], max(dev, dev2)
