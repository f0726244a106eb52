"""Ruckig time-optimal, jerk-limited joint trajectories and the validator every trajectory passes before sending.

A trajectory here is a :class:`JointTrajectory` (ROS-free): sample times (N,) seconds from its start and
positions / velocities / accelerations (N, 8) in arm-vector order. Multi-point motions are chained
point-to-point Ruckig segments (Ruckig's intermediate waypoints need its cloud API; chaining works offline).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from glassloc_ros.arm.description import ARM_JOINTS
from glassloc_ros.arm.kinematics import ArmInputError, arm_limits


@dataclass(frozen=True)
class TrajectoryLimits:
    """Kinematic limits per arm joint (8,): position bounds (inf for roll joints), |v|, |a|, |jerk| maxima."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration", "jerk"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (len(ARM_JOINTS),) or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ArmInputError(f"{name} limits must be {len(ARM_JOINTS)} positive finite values")

    @classmethod
    def fetch(
        cls,
        *,
        velocity_scale: float = 0.5,
        acceleration: Sequence[float] | float | None = None,
        jerk: Sequence[float] | float | None = None,
    ) -> TrajectoryLimits:
        """Fetch URDF position/velocity limits; velocity scaled by ``velocity_scale`` (0, 1].

        The URDF publishes no acceleration or jerk limits; the defaults (torso 0.3 m/s^2 and 3 m/s^3, arm
        1.5 rad/s^2 and 10 rad/s^3) are conservative choices, set in ``config/arm_executor.yaml``.
        """
        if not 0 < velocity_scale <= 1:
            raise ArmInputError(f"velocity_scale must be in (0, 1], got {velocity_scale}")
        lim = arm_limits()
        n = len(ARM_JOINTS)
        acc = np.array([0.3] + [1.5] * (n - 1)) if acceleration is None else np.broadcast_to(acceleration, (n,))
        jrk = np.array([3.0] + [10.0] * (n - 1)) if jerk is None else np.broadcast_to(jerk, (n,))
        return cls(lim.lower, lim.upper, lim.velocity * velocity_scale, np.array(acc, float), np.array(jrk, float))


@dataclass
class JointTrajectory:
    """Sampled joint trajectory: times (N,) s from start, positions/velocities/accelerations (N, 8)."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    joint_names: tuple[str, ...] = ARM_JOINTS
    segment_ends: list[float] = field(default_factory=list)  # time of each chained segment's end

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0

    def __len__(self) -> int:
        return len(self.times)

    def then(self, other: JointTrajectory) -> JointTrajectory:
        """Concatenate ``other`` after this one (its first sample replaces our last, same state)."""
        if len(self) == 0:
            return other
        t0 = self.duration
        return JointTrajectory(
            np.concatenate([self.times, other.times[1:] + t0]),
            np.concatenate([self.positions, other.positions[1:]]),
            np.concatenate([self.velocities, other.velocities[1:]]),
            np.concatenate([self.accelerations, other.accelerations[1:]]),
            self.joint_names,
            [*self.segment_ends, *(t + t0 for t in other.segment_ends)],
        )


class PlanStatus(enum.Enum):
    SUCCESS = "success"
    LIMITS = "limits"  # a waypoint or boundary state is outside the limits, or Ruckig found no profile
    INVALID = "invalid"


@dataclass
class PlanResult:
    status: PlanStatus
    trajectory: JointTrajectory | None
    reason: str = ""
    ruckig_duration_s: float = 0.0  # Ruckig's own duration (sum over segments)

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SUCCESS


def _sample(traj: Trajectory, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    T = traj.duration
    n = max(1, int(np.ceil(T / dt - 1e-9)))
    times = np.minimum(np.arange(n + 1) * dt, T)
    P = np.empty((n + 1, traj.degrees_of_freedom))
    V, A = np.empty_like(P), np.empty_like(P)
    for i, t in enumerate(times):
        P[i], V[i], A[i] = traj.at_time(float(t))
    return times, P, V, A


def plan_segment(
    q_start: np.ndarray,
    q_goal: np.ndarray,
    limits: TrajectoryLimits,
    *,
    v_start: np.ndarray | None = None,
    a_start: np.ndarray | None = None,
    v_goal: np.ndarray | None = None,
    dt: float = 0.01,
) -> PlanResult:
    """Time-optimal jerk-limited segment from (q, v, a)_start to (q_goal, v_goal, a = 0), sampled every ``dt``."""
    n = len(ARM_JOINTS)
    q_start = np.asarray(q_start, dtype=np.float64).reshape(-1)
    q_goal = np.asarray(q_goal, dtype=np.float64).reshape(-1)
    if q_start.shape != (n,) or q_goal.shape != (n,):
        raise ArmInputError(f"start and goal must have {n} values, got {q_start.shape} and {q_goal.shape}")
    if not (np.all(np.isfinite(q_start)) and np.all(np.isfinite(q_goal))):
        raise ArmInputError("start or goal contains NaN or infinite values")
    if not dt > 0:
        raise ArmInputError(f"dt must be positive, got {dt}")
    for name, q in (("start", q_start), ("goal", q_goal)):
        bad = np.flatnonzero((q < limits.lower - 1e-9) | (q > limits.upper + 1e-9))
        if bad.size:
            j = bad[0]
            return PlanResult(
                PlanStatus.LIMITS,
                None,
                f"{name} {ARM_JOINTS[j]} = {q[j]:.4f} outside [{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]",
            )
    inp = InputParameter(n)
    inp.current_position = q_start.tolist()
    inp.current_velocity = np.zeros(n).tolist() if v_start is None else np.asarray(v_start, float).tolist()
    inp.current_acceleration = np.zeros(n).tolist() if a_start is None else np.asarray(a_start, float).tolist()
    inp.target_position = q_goal.tolist()
    inp.target_velocity = np.zeros(n).tolist() if v_goal is None else np.asarray(v_goal, float).tolist()
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    traj = Trajectory(n)
    try:
        result = Ruckig(n).calculate(inp, traj)
    except RuntimeError as exc:  # Ruckig raises on inputs it rejects (e.g. target velocity above the limit)
        return PlanResult(PlanStatus.LIMITS, None, f"Ruckig rejected the segment: {exc}")
    if result != Result.Working:
        return PlanResult(PlanStatus.LIMITS, None, f"Ruckig found no trajectory ({result})")
    times, P, V, A = _sample(traj, dt)
    P[-1] = q_goal  # exact end (at_time(duration) equals it to rounding)
    return PlanResult(
        PlanStatus.SUCCESS, JointTrajectory(times, P, V, A, segment_ends=[float(times[-1])]), "", traj.duration
    )


def plan_chain(
    waypoints: Sequence[np.ndarray] | np.ndarray,
    limits: TrajectoryLimits,
    *,
    waypoint_velocities: Sequence[np.ndarray] | None = None,
    dt: float = 0.01,
) -> PlanResult:
    """Chain point-to-point segments through ``waypoints`` (K, 8); start and end at rest.

    ``waypoint_velocities`` (K, 8) optionally gives the velocity to pass each waypoint with (first and last are
    forced to zero), which keeps a densely sampled Cartesian path moving instead of stopping at every point.
    """
    W = np.asarray(waypoints, dtype=np.float64)
    if W.ndim != 2 or W.shape[0] < 2 or W.shape[1] != len(ARM_JOINTS):
        raise ArmInputError(f"waypoints must be (K >= 2, {len(ARM_JOINTS)}), got {W.shape}")
    Vw = np.zeros_like(W) if waypoint_velocities is None else np.array(waypoint_velocities, dtype=np.float64)
    Vw[0] = 0.0
    Vw[-1] = 0.0
    total: JointTrajectory | None = None
    ruckig_total = 0.0
    for k in range(len(W) - 1):
        res = plan_segment(W[k], W[k + 1], limits, v_start=Vw[k], v_goal=Vw[k + 1], dt=dt)
        if not res.success:
            return PlanResult(res.status, None, f"segment {k}: {res.reason}")
        ruckig_total += res.ruckig_duration_s
        total = res.trajectory if total is None else total.then(res.trajectory)
    return PlanResult(PlanStatus.SUCCESS, total, "", ruckig_total)


def plan_stop(q: np.ndarray, v: np.ndarray, a: np.ndarray, limits: TrajectoryLimits, *, dt: float = 0.01) -> PlanResult:
    """Jerk-limited stop from a moving state: Ruckig's velocity interface to zero velocity and acceleration."""
    n = len(ARM_JOINTS)
    inp = InputParameter(n)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = np.asarray(q, float).tolist()
    inp.current_velocity = np.asarray(v, float).tolist()
    inp.current_acceleration = np.asarray(a, float).tolist()
    inp.target_velocity = np.zeros(n).tolist()
    inp.target_acceleration = np.zeros(n).tolist()
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    traj = Trajectory(n)
    result = Ruckig(n).calculate(inp, traj)
    if result != Result.Working:
        return PlanResult(PlanStatus.LIMITS, None, f"Ruckig found no stopping trajectory ({result})")
    times, P, V, A = _sample(traj, dt)
    return PlanResult(PlanStatus.SUCCESS, JointTrajectory(times, P, V, A), "", traj.duration)


@dataclass(frozen=True)
class Violation:
    kind: str  # position | velocity | acceleration | jerk | time | finite
    joint: str
    index: int
    value: float
    limit: float

    def __str__(self) -> str:
        return f"{self.kind} of {self.joint} at sample {self.index}: {self.value:.6g} exceeds {self.limit:.6g}"


@dataclass
class ValidationReport:
    violations: list[Violation]

    @property
    def ok(self) -> bool:
        return not self.violations

    @property
    def reason(self) -> str:
        if self.ok:
            return ""
        more = f" (+{len(self.violations) - 1} more)" if len(self.violations) > 1 else ""
        return str(self.violations[0]) + more


def validate_trajectory(
    traj: JointTrajectory,
    limits: TrajectoryLimits,
    *,
    rtol: float = 1e-6,
    max_violations: int = 20,
) -> ValidationReport:
    """Check every sample against position, velocity, acceleration and jerk limits.

    Velocities and accelerations are checked as given and, independently of what the sender claims, as finite
    differences of positions (mean velocity over each interval) and of accelerations (mean jerk, exact for
    Ruckig's piecewise-constant jerk). Times must be finite and strictly increasing.
    """
    out: list[Violation] = []
    names = traj.joint_names
    t = np.asarray(traj.times, dtype=np.float64)
    P, V, A = (np.asarray(x, dtype=np.float64) for x in (traj.positions, traj.velocities, traj.accelerations))
    for name, X in (("positions", P), ("velocities", V), ("accelerations", A)):
        if X.shape != (len(t), len(names)):
            raise ArmInputError(f"{name} must be ({len(t)}, {len(names)}), got {X.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(P)) and np.all(np.isfinite(V)) and np.all(np.isfinite(A))):
        return ValidationReport([Violation("finite", "*", -1, np.nan, np.nan)])
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        return ValidationReport([Violation("time", "*", i + 1, float(t[i + 1]), float(t[i]))])

    def check(kind: str, X: np.ndarray, lo: np.ndarray, hi: np.ndarray, offset: int = 0) -> None:
        tol_hi = np.abs(hi) * rtol + 1e-9
        tol_lo = np.abs(lo) * rtol + 1e-9
        bad = np.argwhere((hi + tol_hi < X) | (lo - tol_lo > X))
        for i, j in bad[: max_violations - len(out)]:
            lim = hi[j] if X[i, j] > hi[j] else lo[j]
            out.append(Violation(kind, names[j], int(i) + offset, float(X[i, j]), float(lim)))

    check("position", P, limits.lower, limits.upper)
    check("velocity", V, -limits.velocity, limits.velocity)
    check("acceleration", A, -limits.acceleration, limits.acceleration)
    if len(t) > 1:
        check("mean velocity", np.diff(P, axis=0) / dt[:, None], -limits.velocity, limits.velocity, 1)
        check("jerk", np.diff(A, axis=0) / dt[:, None], -limits.jerk, limits.jerk, 1)
    return ValidationReport(out)
