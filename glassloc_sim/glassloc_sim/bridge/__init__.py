"""pybullet core of the Fetch bridge: the robot, table, tray and glassware with physics (ROS-free)."""

from glassloc_sim.bridge.sim import DEFAULT_T_WORLD_BASE, FetchSim, GripperState, SimInputError

__all__ = ["DEFAULT_T_WORLD_BASE", "FetchSim", "GripperState", "SimInputError"]
