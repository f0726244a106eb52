"""Grasp sources of the protocol's reference modes: the oracle (``gt-grasps``) and the floor (``random``).

- :func:`ground_truth_grasps`: for every object still on the table, the grasp computed from its ground-truth
  mesh and pose (:func:`glassloc_sim.bridge.pick.ground_truth_grasp`, the arm benchmark's grasp). An oracle: it
  is reported as the ceiling that execution sets, never as the system.
- :func:`random_grasps`: grasps drawn uniformly in the fixed workspace with the detector's own validity
  limits (centre above the table, approach from the robot's side within the detector's azimuth bound, pitched
  0-30 degrees down, fingers closing horizontally): the floor any detector has to beat. No ground truth.
Both answer in the world frame, as the grasp detector does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from glassloc_ros.world import World
from glassloc_sim.bridge.pick import ground_truth_grasp
from glassloc_sim.protocol.table import ObjectState


@dataclass(frozen=True)
class SourceGrasp:
    T_world_grasp: np.ndarray
    width_m: float
    score: float
    key: str = ""  # the object it was computed for (oracle only)


#: Turns (degrees) of an upright object's ground-truth grasp about the object's vertical axis: a cup is the same
#: from every side, and a side grasp turned away from the straight line to the base often reaches where the
#: straight one puts the elbow into the table.
ORACLE_TURNS_DEG = (0.0, 20.0, -20.0, 40.0, -40.0, 60.0, -60.0)


def ground_truth_grasps(poses: dict[str, np.ndarray], state: dict[str, ObjectState], world: World) -> list[SourceGrasp]:
    """Ground-truth grasps (world frame) of every object on the table, in key order: per upright object its
    grasp turned about the object's axis by each of :data:`ORACLE_TURNS_DEG`; per flat object (the spoon, held
    from above) its one grasp."""
    T_wb = world.T_world_base
    T_bw = np.linalg.inv(T_wb)
    out = []
    for key in sorted(poses):
        s = state[key]
        if not s.on_table or s.knocked_over:
            continue
        G, width, ob = ground_truth_grasp(s.name, T_bw @ poses[key])
        turns = ORACLE_TURNS_DEG if ob.kind == "cylinder" else (0.0,)
        about = np.eye(4)
        about[:2, 3] = ob.T_base_obj[:2, 3]  # the object's axis (base_link)
        for turn in turns:
            c, sn = math.cos(math.radians(turn)), math.sin(math.radians(turn))
            R = np.eye(4)
            R[:2, :2] = [[c, -sn], [sn, c]]
            out.append(SourceGrasp(T_wb @ about @ R @ np.linalg.inv(about) @ G, float(width), 1.0, key))
    return out


def random_grasps(
    rng: np.random.Generator,
    world: World,
    n: int = 10,
    *,
    max_azimuth_rad: float = 1.0,
    max_pitch_deg: float = 30.0,
    z_range_m: tuple[float, float] = (0.03, 0.12),
    width_m: float = 0.09,
) -> list[SourceGrasp]:
    """``n`` random valid grasps in ``world``'s workspace (world frame; x = approach, z = closing direction)."""
    lo, hi = np.asarray(world.workspace_min), np.asarray(world.workspace_max)
    base_xy = np.asarray(world.base_xyz_yaw[:2])
    out = []
    for _ in range(n):
        p = np.array([rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1]), rng.uniform(*z_range_m)])
        outward = math.atan2(p[1] - base_xy[1], p[0] - base_xy[0])
        yaw = outward + rng.uniform(-max_azimuth_rad, max_azimuth_rad)
        pitch = math.radians(rng.uniform(0.0, max_pitch_deg))
        horiz = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        approach = math.cos(pitch) * horiz + np.array([0.0, 0.0, -math.sin(pitch)])
        closing = np.cross([0.0, 0.0, 1.0], horiz)
        T = np.eye(4)
        T[:3, 0], T[:3, 2] = approach, closing
        T[:3, 1] = np.cross(closing, approach)
        T[:3, 3] = p
        out.append(SourceGrasp(T, width_m, float(rng.uniform())))
    out.sort(key=lambda g: -g.score)
    return out
