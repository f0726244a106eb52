"""Adapter: the pybullet :class:`FetchSim` as a :class:`glassloc_ros.arm.execution.Robot` (stepping in-process).

Used by the simulator's pick tests and the arm benchmark; the ROS path goes through the ``fetch_bridge`` node.
"""

from __future__ import annotations

import numpy as np

from glassloc_ros.arm.trajectory import JointTrajectory
from glassloc_sim.bridge.sim import FetchSim


class SimRobot:
    """Blocking robot calls that advance the simulation (sim time, not wall time)."""

    def __init__(self, sim: FetchSim) -> None:
        self.sim = sim

    def arm_positions(self) -> np.ndarray:
        return self.sim.arm_positions()

    def send_trajectory(self, traj: JointTrajectory) -> None:
        self.sim.follow(traj.times, traj.positions, traj.velocities, traj.joint_names)

    def wait_trajectory(self, timeout_s: float) -> bool:
        ok = self.sim.run_until_idle(timeout_s)
        self.sim.step(int(0.1 / self.sim.dt))  # let the arm settle on the final point
        return ok

    def set_gripper(self, width_m: float, force_n: float) -> None:
        self.sim.set_gripper_width(width_m, force_n=force_n)

    def wait_gripper(self, timeout_s: float) -> float:
        return self.sim.settle_gripper(timeout_s).width_m

    def stop(self) -> None:
        """The simulator's jerk-limited stop, stepped until the arm holds."""
        self.sim.stop()
        self.sim.run_until_idle(5.0)
