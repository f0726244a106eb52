"""Ground-truth grasps on the simulator's glassware and a full pick-and-place in the pybullet Fetch.

A ground-truth grasp is a horizontal side grasp at half the object's height, approaching along the line from the
robot to the object, with the pad centre set back so the palm stays 1 cm clear of the object; the width is the
chord the pads close on. Used by the tests, the arm benchmark and as the reference a detected grasp is compared
with. (The flat spoon gets a top-down grasp across its handle.)
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from glassloc_ros.arm import pick_place as _pp
from glassloc_ros.arm.execution import ExecResult, ExecStatus, execute_plan
from glassloc_ros.arm.grasp_plan import GraspPlanConfig, GraspPlanner
from glassloc_ros.arm.kinematics import FetchKinematics, Obstacle
from glassloc_ros.arm.pick_place import PickScene, PlaceOrder, TrayModel, plan_tray_pick
from glassloc_ros.arm.place import tray_place_candidates
from glassloc_ros.arm.trajectory import TrajectoryLimits
from glassloc_sim.bridge.robot import SimRobot
from glassloc_sim.bridge.sim import FetchSim
from glassloc_sim.glassware import OBJECT_NAMES, Tray, make_object

PALM_SETBACK_M = 0.03  # pad centre to palm front (gripper_link x), see the URDF shapes


def scene_obstacles(sim: FetchSim, *, exclude: Sequence[str] = ()) -> list[Obstacle]:
    """The planner's collision scene in base_link: table top slab, the tray's five boxes and every object in
    the simulation except those in ``exclude`` (each as its bounding shape, see :func:`object_obstacle`)."""
    sc = pick_scene(sim)
    boxes = sc.tray.boxes() if sc.tray is not None else []
    return [*sc.static, *boxes, *(ob for key, ob in sc.objects.items() if key not in exclude)]


def object_name(key: str) -> str:
    """Glassware name of a simulation object key such as ``tall_cup_2``."""
    return max((n for n in OBJECT_NAMES if key.startswith(n)), key=len, default=key)


@functools.lru_cache(maxsize=32)
def object_vertices(name: str) -> np.ndarray:
    """The glassware mesh's vertices (object frame; cached: building a mesh takes ~0.1 s)."""
    V = make_object(name).vertices
    V.setflags(write=False)
    return V


def object_obstacle(name: str, T_base_obj: np.ndarray, *, key: str = "target") -> Obstacle:
    """Bounding shape of glassware ``name`` at ``T_base_obj`` (base_link): a cylinder for upright objects of
    revolution (the largest radius, the object's height), else the box bounding its vertices with z vertical
    and x along the object's x axis (so the box's bottom is the object's real lowest point even when it lies
    tilted, as the spoon does). Any frame with z up works (base_link or the scene's world)."""
    V = object_vertices(name)
    lo, hi = V.min(axis=0), V.max(axis=0)
    T = np.asarray(T_base_obj, dtype=np.float64).copy()
    round_ = abs((hi[0] - lo[0]) - (hi[1] - lo[1])) < 2e-3 and np.allclose((hi[:2] + lo[:2]) / 2, 0.0, atol=1e-3)
    if round_ and T[2, 2] > np.cos(np.radians(5.0)):
        r = float(np.linalg.norm(V[:, :2], axis=1).max())
        T[:3, 3] = (T @ np.array([0.0, 0.0, (lo[2] + hi[2]) / 2, 1.0]))[:3]
        return Obstacle(key, "cylinder", (r, float(hi[2] - lo[2])), T)
    pts = (T[:3, :3] @ V.T).T + T[:3, 3]
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    local = pts @ R  # R^T p for each point
    lo, hi = local.min(axis=0), local.max(axis=0)
    B = np.eye(4)
    B[:3, :3] = R
    B[:3, 3] = R @ ((lo + hi) / 2)
    return Obstacle(key, "box", tuple(float(v) for v in np.maximum(hi - lo, 1e-3)), B)


def ground_truth_grasp(name: str, T_base_obj: np.ndarray) -> tuple[np.ndarray, float, Obstacle]:
    """(T_base_grasp (4, 4), width m, the object as a cylinder obstacle) for object ``name`` at ``T_base_obj``."""
    obj = make_object(name)
    V = obj.vertices
    zmin = V[:, 2].min()
    h = obj.height
    base_pts = (T_base_obj[:3, :3] @ V.T).T + T_base_obj[:3, 3]
    centre = np.array([*base_pts[:, :2].mean(axis=0), 0.0])
    bottom = base_pts[:, 2].min()
    if h < 0.03:  # flat (spoon): top-down across its widest section (the bowl: most of the mass, and a rim
        # whose sides are vertical where the pads touch; the 7 mm handle is too thin to hold)
        xy = base_pts[:, :2] - centre[:2]
        _, _, Vt = np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)
        long_axis = np.array([*Vt[0], 0.0])
        narrow = np.cross([0, 0, 1.0], long_axis)
        s_long, s_narrow = xy @ long_axis[:2], xy @ narrow[:2]
        bins = np.floor((s_long - s_long.min()) / 0.005).astype(int)
        widths = np.array([np.ptp(s_narrow[bins == b]) if np.any(bins == b) else 0.0 for b in range(bins.max() + 1)])
        b = int(np.argmax(widths))
        sel = bins == b
        mid_narrow = 0.5 * (s_narrow[sel].min() + s_narrow[sel].max())
        centre = centre + float(s_long[sel].mean()) * long_axis + mid_narrow * narrow
        width = float(widths[b]) + 0.004
        G = np.eye(4)
        G[:3, 0] = [0, 0, -1.0]
        G[:3, 2] = narrow
        G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])
        G[:3, 3] = [centre[0], centre[1], bottom + PALM_SETBACK_M + 0.002]  # pad tips 2 mm above the table
        return G, min(width, 0.1), object_obstacle(name, T_base_obj)
    # Approach pitched 15 deg down from horizontal, from the robot's side.
    # Grasp height: where the wall is most nearly vertical (a tapered wall squeezes the object out of the pads:
    # the wine cup's bowl bottom slides down to the stem), nearest mid-height on ties; at least 6 cm up so the
    # wrist clears the table, at most 1.5 cm below the rim.
    r_all = np.linalg.norm(V[:, :2], axis=1)
    heights = np.arange(min(0.06, h - 0.015), h - 0.015 + 1e-9, 0.005)
    pad = 0.016  # half the pad height plus a margin: the wall must be vertical over the whole pad
    spread = np.array([np.ptp(r_all[np.abs(V[:, 2] - (zmin + z)) < pad]) for z in heights]) / (2 * pad)
    # ... and where the palm (6 cm tall) clearing the widest part within its height still leaves the pads
    # around most of the object's width (a wine glass: the stem between foot and bowl, not the bowl's bottom).
    r_pad = np.array([r_all[np.abs(V[:, 2] - (zmin + z)) < 0.01].max() for z in heights])
    r_palm = np.array([r_all[np.abs(V[:, 2] - (zmin + z)) < 0.032].max() for z in heights])
    setback = np.maximum(0.0, r_palm + 0.01 - PALM_SETBACK_M)
    bad = setback > 0.6 * r_pad
    zg_rel = float(heights[np.argmin(spread + 0.1 * np.abs(heights - 0.5 * h) / h + 10.0 * bad)])
    band = np.abs(V[:, 2] - (zmin + zg_rel)) < 0.01
    r = float(np.linalg.norm(V[band, :2], axis=1).max())
    # The palm is 6 cm tall: it must clear the object's widest part within its height, not only at the pads.
    palm_band = np.abs(V[:, 2] - (zmin + zg_rel)) < 0.032
    r_palm = float(np.linalg.norm(V[palm_band, :2], axis=1).max())
    horiz = np.array([centre[0], centre[1], 0.0])
    horiz /= np.linalg.norm(horiz)
    pitch = np.radians(15.0)
    approach = np.cos(pitch) * horiz + np.array([0, 0, -np.sin(pitch)])
    d = max(0.0, r_palm + 0.01 - PALM_SETBACK_M)  # pad centre set back from the axis towards the robot
    chord = 2 * np.sqrt(max(r * r - d * d, 1e-6))
    G = np.eye(4)
    G[:3, 0] = approach
    G[:3, 2] = np.cross([0, 0, 1.0], horiz)  # fingers close horizontally
    G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])  # about -z: the camera side up
    G[:3, 3] = np.array([centre[0], centre[1], bottom + zg_rel]) - d * horiz
    # Width (the opening before closing, glassloc_msgs/Grasp): the pads span the axis, so they close on the
    # full diameter at the grasp height; the chord at the pad centre is the least they meet.
    return G, float(min(max(chord, 2 * r), 0.1)), object_obstacle(name, T_base_obj)


@dataclass
class PickOutcome:
    success: bool  # object ends inside the tray footprint, its frame (resting plane) within 3 cm of the tray bottom
    reason: str
    plan_s: float  # wall time to plan
    cycle_s: float  # simulated time from first motion to retreat done
    execution: ExecResult | None
    final_position_base: np.ndarray
    plan_note: str = ""  # which place candidate was used


def in_tray(sim: FetchSim, T_world_obj: np.ndarray) -> bool:
    if sim.tray_T is None:
        return False
    p = np.linalg.inv(sim.tray_T) @ np.append(T_world_obj[:3, 3], 1.0)
    sx, sy, _ = sim.tray_size
    return bool(abs(p[0]) < sx / 2 and abs(p[1]) < sy / 2 and -0.01 < p[2] < 0.03)


#: Re-exported from the shared planning core (glassloc_ros.arm.pick_place).
FLAT_GRIPPER_FORCE_N = _pp.FLAT_GRIPPER_FORCE_N
FLAT_PLACE_TILTS_DEG = _pp.FLAT_PLACE_TILTS_DEG


def pick_scene(sim: FetchSim) -> PickScene:
    """The simulation as the shared planner's :class:`~glassloc_ros.arm.pick_place.PickScene` (base_link):
    the table top slab, the tray, every object's bounding shape (ground truth, :func:`object_obstacle`)."""
    Tbw = np.linalg.inv(sim.T_world_base)
    T = Tbw @ sim.table_top_T
    T[:3, 3] = (T @ np.array([0, 0, -0.015, 1.0]))[:3]
    table = Obstacle("table", "box", (sim.table_size[0], sim.table_size[1], 0.03), T)
    tray = None
    if sim.tray_T is not None:
        tray = TrayModel(Tbw @ sim.tray_T, tuple(map(float, sim.tray_size)), Tray().wall)
    poses = sim.object_poses()
    objects = {key: object_obstacle(object_name(key), Tbw @ poses[key], key=key) for key in sim.objects}
    return PickScene([table], tray, float((Tbw @ sim.table_top_T)[2, 3]), objects)


def place_pose(sim: FetchSim, T_base_grasp: np.ndarray, T_base_obj: np.ndarray, *, drop_m: float = 0.01) -> np.ndarray:
    """Release pose over the tray centre that keeps the grasp's height above the object's bottom (the
    simplest candidate; :func:`place_candidates` is what picks use)."""
    Tbw = np.linalg.inv(sim.T_world_base)
    tray = Tbw @ sim.tray_T
    P = T_base_grasp.copy()
    P[:2, 3] = tray[:2, 3]
    P[2, 3] = tray[2, 3] + 0.006 + (T_base_grasp[2, 3] - T_base_obj[2, 3]) + drop_m
    return P


def place_candidates(
    sim: FetchSim, name: str, T_base_grasp: np.ndarray, T_base_obj: np.ndarray, *, drop_m: float = 0.01
) -> list[np.ndarray]:
    """Reachable-first release poses over the simulation's tray for object ``name`` held by ``T_base_grasp``
    (its mesh gives the footprint and the release height); flat objects may be released tilted."""
    Tbw = np.linalg.inv(sim.T_world_base)
    obj = make_object(name)
    V = obj.vertices[:: max(1, len(obj.vertices) // 400)]
    pts_base = (T_base_obj[:3, :3] @ V.T).T + T_base_obj[:3, 3]
    G_inv = np.linalg.inv(T_base_grasp)
    pts_grasp = (G_inv[:3, :3] @ pts_base.T).T + G_inv[:3, 3]
    tilts = FLAT_PLACE_TILTS_DEG if obj.height < 0.03 else (0.0,)
    return tray_place_candidates(
        T_base_grasp, Tbw @ sim.tray_T, sim.tray_size, pts_grasp, wall_m=Tray().wall, drop_m=drop_m, tilts_deg=tilts,
        yaws_deg=_pp.place_yaws(T_base_grasp, Tbw @ sim.tray_T, flat=obj.height < 0.03),  # as plan_tray_pick
    )  # fmt: skip


def run_pick(
    sim: FetchSim,
    key: str,
    *,
    kin: FetchKinematics | None = None,
    limits: TrajectoryLimits | None = None,
    rng: np.random.Generator | None = None,
    config: GraspPlanConfig | None = None,
    order: PlaceOrder = PlaceOrder.CENTRE,
) -> PickOutcome:
    """Pick object ``key`` with its ground-truth grasp and place it on the tray, from the arm's current state.

    Plans with :func:`glassloc_ros.arm.pick_place.plan_tray_pick` (the executor node's code path): the
    collision scene is the table, the tray and every other object in the simulation (ground-truth poses); the
    target is an obstacle until the approach and is carried (attached) from the lift to the release; release
    poses are the tray candidates in ``order``.
    """
    kin = kin or FetchKinematics()
    limits = limits or TrajectoryLimits.fetch()
    if key not in sim.objects:
        raise KeyError(f"no object {key!r} in the simulation; have {sorted(sim.objects)}")
    Tbw = np.linalg.inv(sim.T_world_base)
    name = object_name(key)
    T_obj = Tbw @ sim.object_poses()[key]
    G, width, _target = ground_truth_grasp(name, T_obj)
    t0 = time.perf_counter()
    planner = GraspPlanner(kin, limits, config or GraspPlanConfig())
    pp = plan_tray_pick(planner, sim.arm_positions(), G, width, pick_scene(sim), target_key=key, order=order, rng=rng)
    plan = pp.plan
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
    return PickOutcome(ok, why, plan_s, cycle, res, (Tbw @ T_end)[:3, 3], plan.reason)


def run_scene_picks(
    sim: FetchSim,
    *,
    kin: FetchKinematics | None = None,
    limits: TrajectoryLimits | None = None,
    progress=None,
    order: PlaceOrder = PlaceOrder.PACK,
) -> dict[str, PickOutcome]:
    """Clear a cluttered table object by object with ground-truth grasps (the paper's fixed scenes).

    Each round tries the remaining objects in scene order and executes the first pick that plans (a plan needs
    the carried object and every other object clear of the arm); a failed plan leaves the scene untouched, so
    the next object is tried. Release positions fill the tray in ``order`` (default ``PACK``: far and lateral
    first, so later objects still fit; scene E: 3/3 placed, ``CENTRE``: 1/3 before releases could turn about the
    vertical, 3/3 since). Stops when every object is placed
    or none of the rest can be planned.
    Returns ``{key: outcome}`` for the executed picks and the last planning failure of the others.
    """
    kin = kin or FetchKinematics()
    remaining = list(sim.objects)
    results: dict[str, PickOutcome] = {}
    while remaining:
        for key in list(remaining):
            out = run_pick(sim, key, kin=kin, limits=limits, order=order)
            results[key] = out
            if out.execution is not None:  # executed (placed, or failed while moving): next round
                remaining.remove(key)
                if progress is not None:
                    progress(f"clutter pick {key}: {'ok' if out.success else 'FAILED: ' + out.reason[:160]}")
                break
            if progress is not None:
                progress(f"clutter pick {key}: not planned ({out.reason[:120]})")
        else:
            break
    return results


__all__ = [
    "ExecStatus",
    "PickOutcome",
    "ground_truth_grasp",
    "in_tray",
    "object_name",
    "object_obstacle",
    "pick_scene",
    "place_candidates",
    "place_pose",
    "run_pick",
    "run_scene_picks",
    "scene_obstacles",
]
