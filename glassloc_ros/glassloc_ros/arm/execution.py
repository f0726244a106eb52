"""Run a checked :class:`~glassloc_ros.arm.grasp_plan.GraspPlan` on a robot, stage by stage.

The robot is anything with the :class:`Robot` methods: the executor node implements them over ROS topics
(JointTrajectory out, JointState in), the simulator's tests over the pybullet core directly. Every arm
trajectory is validated again right before it is sent, and must start where the arm is.
"""

from __future__ import annotations

import enum
import threading
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from glassloc_ros.arm.grasp_plan import GraspPlan
from glassloc_ros.arm.trajectory import JointTrajectory, TrajectoryLimits, validate_trajectory


class Robot(Protocol):
    def arm_positions(self) -> np.ndarray: ...

    def send_trajectory(self, traj: JointTrajectory) -> None: ...

    def wait_trajectory(self, timeout_s: float) -> bool: ...

    def set_gripper(self, width_m: float, force_n: float) -> None: ...

    def wait_gripper(self, timeout_s: float) -> float: ...

    def stop(self) -> None: ...


class ExecStatus(enum.Enum):
    SUCCESS = "success"
    LIMITS = "limits"
    TIMEOUT = "timeout"
    ABORTED = "aborted"
    GRIPPER_EMPTY = "gripper_empty"
    START_MISMATCH = "start_mismatch"


@dataclass
class ExecResult:
    status: ExecStatus
    reason: str = ""
    stage: str = ""
    duration_s: float = 0.0
    grasp_width_m: float = 0.0

    @property
    def success(self) -> bool:
        return self.status is ExecStatus.SUCCESS


def shift_to_start(traj: JointTrajectory, q_now: np.ndarray, tolerance: float) -> JointTrajectory | None:
    """The planned trajectory if the arm is within ``tolerance`` of its start (continuous joints may differ
    by whole turns, which are absorbed); None if the arm is elsewhere."""
    d = np.asarray(q_now) - traj.positions[0]
    turns = np.round(d / (2 * np.pi))
    from glassloc_ros.arm.kinematics import arm_limits

    turns[~arm_limits().continuous] = 0.0
    if np.max(np.abs(d - 2 * np.pi * turns)) > tolerance:
        return None
    if not np.any(turns):
        return traj
    off = 2 * np.pi * turns
    return JointTrajectory(
        traj.times, traj.positions + off, traj.velocities, traj.accelerations, traj.joint_names, traj.segment_ends
    )


def execute_plan(
    plan: GraspPlan,
    robot: Robot,
    limits: TrajectoryLimits,
    *,
    cancel: threading.Event | None = None,
    start_tolerance: float = 0.05,
    timeout_margin_s: float = 5.0,
    min_grasp_width_m: float = 0.004,
    on_stage=None,
) -> ExecResult:
    """Execute ``plan``; stops at the first failure (the arm holds where it is)."""
    t0 = time.monotonic()
    if not plan.success:
        raise ValueError(f"refusing to execute a failed plan ({plan.status.value}: {plan.reason})")
    cancel = cancel or threading.Event()
    grasp_width = 0.0
    for stage in plan.stages:
        if cancel.is_set():
            robot.stop()
            return ExecResult(ExecStatus.ABORTED, "cancelled", stage.name, time.monotonic() - t0)
        if on_stage is not None:
            on_stage(stage)
        if stage.kind == "gripper":
            robot.set_gripper(stage.gripper_width_m, stage.gripper_force_n)
            width = robot.wait_gripper(5.0)
            if stage.expect_object:
                grasp_width = width
                if width < min_grasp_width_m:
                    return ExecResult(
                        ExecStatus.GRIPPER_EMPTY,
                        f"gripper closed on nothing (width {width * 1000:.1f} mm < {min_grasp_width_m * 1000:.1f})",
                        stage.name,
                        time.monotonic() - t0,
                        width,
                    )
            continue
        traj = shift_to_start(stage.trajectory, robot.arm_positions(), start_tolerance)
        if traj is None:
            return ExecResult(
                ExecStatus.START_MISMATCH,
                f"arm is not at the start of '{stage.name}' (moved since planning?)",
                stage.name,
                time.monotonic() - t0,
            )
        rep = validate_trajectory(traj, limits)
        if not rep.ok:
            return ExecResult(ExecStatus.LIMITS, rep.reason, stage.name, time.monotonic() - t0)
        robot.send_trajectory(traj)
        if not robot.wait_trajectory(traj.duration + timeout_margin_s):
            robot.stop()
            if cancel.is_set():
                return ExecResult(ExecStatus.ABORTED, "cancelled during motion", stage.name, time.monotonic() - t0)
            return ExecResult(ExecStatus.TIMEOUT, f"'{stage.name}' did not finish in time", stage.name)
        if stage.name == "lift" and grasp_width > 0:
            w = robot.wait_gripper(0.5)
            if w < min_grasp_width_m:
                return ExecResult(ExecStatus.GRIPPER_EMPTY, "object slipped out while lifting", stage.name)
    return ExecResult(ExecStatus.SUCCESS, "", "", time.monotonic() - t0, grasp_width)
