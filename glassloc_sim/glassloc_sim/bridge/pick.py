"""Ground-truth grasps on the simulator's glassware and a full pick-and-place in the pybullet Fetch.

A ground-truth grasp is a horizontal side grasp at half the object's height, approaching along the line from the
robot to the object, with the pad centre set back so the palm stays 1 cm clear of the object; the width is the
chord the pads close on. Used by the tests, the arm benchmark and as the reference a detected grasp is compared
with. (The flat spoon gets a top-down grasp across its handle.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from glassloc_ros.arm.execution import ExecResult, ExecStatus, execute_plan
from glassloc_ros.arm.grasp_plan import GraspPlanner
from glassloc_ros.arm.kinematics import FetchKinematics, Obstacle
from glassloc_ros.arm.trajectory import TrajectoryLimits
from glassloc_sim.bridge.robot import SimRobot
from glassloc_sim.bridge.sim import FetchSim
from glassloc_sim.glassware import OBJECT_NAMES, make_object

PALM_SETBACK_M = 0.03  # pad centre to palm front (gripper_link x), see the URDF shapes


def scene_obstacles(sim: FetchSim) -> list[Obstacle]:
    """Table top slab and tray (as its bounding box floor) in base_link, for the planner's collision check."""
    Tbw = np.linalg.inv(sim.T_world_base)
    T = Tbw @ sim.table_top_T
    T[:3, 3] = (T @ np.array([0, 0, -0.015, 1.0]))[:3]
    obs = [Obstacle("table", "box", (sim.table_size[0], sim.table_size[1], 0.03), T)]
    if sim.tray_T is not None:
        Tt = Tbw @ sim.tray_T
        Tt[:3, 3] = (Tt @ np.array([0, 0, 0.003, 1.0]))[:3]
        obs.append(Obstacle("tray_floor", "box", (sim.tray_size[0], sim.tray_size[1], 0.006), Tt))
    return obs


def ground_truth_grasp(name: str, T_base_obj: np.ndarray) -> tuple[np.ndarray, float, Obstacle]:
    """(T_base_grasp (4, 4), width m, the object as a cylinder obstacle) for object ``name`` at ``T_base_obj``."""
    obj = make_object(name)
    V = obj.vertices
    zmin = V[:, 2].min()
    h = obj.height
    base_pts = (T_base_obj[:3, :3] @ V.T).T + T_base_obj[:3, 3]
    centre = np.array([*base_pts[:, :2].mean(axis=0), 0.0])
    bottom = base_pts[:, 2].min()
    if h < 0.03:  # flat (spoon): top-down, fingers across the object's narrow axis
        xy = base_pts[:, :2] - centre[:2]
        _, _, Vt = np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)
        long_axis = np.array([*Vt[0], 0.0])
        narrow = np.cross([0, 0, 1.0], long_axis)
        width = float(np.ptp(xy @ narrow[:2])) + 0.004
        G = np.eye(4)
        G[:3, 0] = [0, 0, -1.0]
        G[:3, 2] = narrow
        G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])
        G[:3, 3] = [centre[0], centre[1], bottom + PALM_SETBACK_M + 0.002]  # pad tips 2 mm above the table
        return G, min(width, 0.1), Obstacle("target", "cylinder", (float(np.abs(xy).max()), h), _at(centre, bottom, h))
    # Grasp height: mid-height, but at least 6 cm above the table so the wrist clears it; approach pitched
    # 15 deg down from horizontal, from the robot's side.
    zg_rel = max(0.5 * h, min(h - 0.015, 0.06))
    band = np.abs(V[:, 2] - (zmin + zg_rel)) < 0.01
    r = float(np.linalg.norm(V[band, :2], axis=1).max())
    horiz = np.array([centre[0], centre[1], 0.0])
    horiz /= np.linalg.norm(horiz)
    pitch = np.radians(15.0)
    approach = np.cos(pitch) * horiz + np.array([0, 0, -np.sin(pitch)])
    d = max(0.0, r + 0.01 - PALM_SETBACK_M)  # pad centre set back from the axis towards the robot
    chord = 2 * np.sqrt(max(r * r - d * d, 1e-6))
    G = np.eye(4)
    G[:3, 0] = approach
    G[:3, 2] = np.cross([0, 0, 1.0], horiz)  # fingers close horizontally
    G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])  # about -z: the camera side up
    G[:3, 3] = np.array([centre[0], centre[1], bottom + zg_rel]) - d * horiz
    r_max = float(np.linalg.norm(V[:, :2], axis=1).max())
    return G, float(min(chord, 0.1)), Obstacle("target", "cylinder", (r_max, h), _at(centre, bottom, h))


def _at(centre, bottom, h) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [centre[0], centre[1], bottom + h / 2]
    return T


@dataclass
class PickOutcome:
    success: bool  # object ends inside the tray footprint, above its floor, at rest
    reason: str
    plan_s: float  # wall time to plan
    cycle_s: float  # simulated time from first motion to retreat done
    execution: ExecResult | None
    final_position_base: np.ndarray


def in_tray(sim: FetchSim, T_world_obj: np.ndarray) -> bool:
    if sim.tray_T is None:
        return False
    p = np.linalg.inv(sim.tray_T) @ np.append(T_world_obj[:3, 3], 1.0)
    sx, sy, _ = sim.tray_size
    return bool(abs(p[0]) < sx / 2 and abs(p[1]) < sy / 2 and -0.01 < p[2] < 0.25)


def place_pose(sim: FetchSim, T_base_grasp: np.ndarray, T_base_obj: np.ndarray, *, drop_m: float = 0.01) -> np.ndarray:
    """Release pose over the tray centre that keeps the grasp's height above the object's bottom."""
    Tbw = np.linalg.inv(sim.T_world_base)
    tray = Tbw @ sim.tray_T
    P = T_base_grasp.copy()
    P[:2, 3] = tray[:2, 3]
    P[2, 3] = tray[2, 3] + 0.006 + (T_base_grasp[2, 3] - T_base_obj[2, 3]) + drop_m
    return P


def run_pick(
    sim: FetchSim,
    key: str,
    *,
    kin: FetchKinematics | None = None,
    limits: TrajectoryLimits | None = None,
    rng: np.random.Generator | None = None,
) -> PickOutcome:
    """Pick object ``key`` with its ground-truth grasp and place it on the tray, from the arm's current state."""
    kin = kin or FetchKinematics()
    limits = limits or TrajectoryLimits.fetch()
    kin.set_obstacles(scene_obstacles(sim))
    Tbw = np.linalg.inv(sim.T_world_base)
    name = max((n for n in OBJECT_NAMES if key.startswith(n)), key=len, default=key)
    T_obj = Tbw @ sim.object_poses()[key]
    obj = make_object(name)
    T_bottom = T_obj.copy()
    T_bottom[2, 3] = ((T_obj[:3, :3] @ obj.vertices.T).T + T_obj[:3, 3])[:, 2].min()
    G, width, target = ground_truth_grasp(name, T_obj)
    P = place_pose(sim, G, T_bottom)
    t0 = time.perf_counter()
    plan = GraspPlanner(kin, limits).plan_pick_place(sim.arm_positions(), G, P, width_m=width, rng=rng, target=target)
    plan_s = time.perf_counter() - t0
    if not plan.success:
        return PickOutcome(False, f"planning: {plan.reason}", plan_s, 0.0, None, T_obj[:3, 3])
    t_sim = sim.time_s
    res = execute_plan(plan, SimRobot(sim), limits)
    cycle = sim.time_s - t_sim
    sim.step(int(1.0 / sim.dt))  # let it come to rest
    T_end = sim.object_poses()[key]
    ok = res.success and in_tray(sim, T_end)
    why = "" if ok else (res.reason or "object not in the tray")
    return PickOutcome(ok, why, plan_s, cycle, res, (Tbw @ T_end)[:3, 3])


__all__ = ["ExecStatus", "PickOutcome", "ground_truth_grasp", "in_tray", "place_pose", "run_pick", "scene_obstacles"]
