"""The simulated table read as the protocol's outcomes (ground truth: it scores, it never plans).

From the bridge's ``sim/object_poses`` (world frame): an object is *on the tray* when its frame lies inside the
tray's footprint at most 3 cm above its floor (the simulator's own test, :func:`glassloc_sim.bridge.pick.in_tray`);
*fallen* when it is below the table top (off the table); *knocked over* when an upright object's axis leans more
than 30 degrees (the flat spoon is never upright, so only its fall counts).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from glassloc_sim.bridge.pick import object_name
from glassloc_sim.glassware import make_object
from glassloc_sim.scenes.spec import SceneSpec

KNOCKED_TILT_DEG = 30.0
FALLEN_BELOW_M = 0.05
FLAT_HEIGHT_M = 0.03


@dataclass(frozen=True)
class ObjectState:
    key: str
    name: str
    position: tuple[float, float, float]
    on_tray: bool
    fallen: bool
    knocked_over: bool

    @property
    def on_table(self) -> bool:
        """Still to be picked: on the table (not on the tray, not fallen)."""
        return not self.on_tray and not self.fallen


@functools.cache
def _flat(name: str) -> bool:
    return make_object(name).height < FLAT_HEIGHT_M


def table_state(poses: dict[str, np.ndarray], spec: SceneSpec) -> dict[str, ObjectState]:
    """``{key: ObjectState}`` for world poses ``{key: T_world_obj}`` on the table and tray of ``spec``."""
    T_table = spec.table.pose.matrix()
    T_tray = T_table @ spec.tray.pose.matrix() if spec.tray.enabled else None
    sx, sy, _ = spec.tray.size
    top_z = float(T_table[2, 3])
    out = {}
    for key, T in poses.items():
        name = object_name(key)
        p = np.asarray(T[:3, 3], dtype=np.float64)
        on_tray = False
        if T_tray is not None:
            q = np.linalg.inv(T_tray) @ np.append(p, 1.0)
            on_tray = bool(abs(q[0]) < sx / 2 and abs(q[1]) < sy / 2 and -0.01 < q[2] < 0.03)
        fallen = bool(p[2] < top_z - FALLEN_BELOW_M)
        tilt = float(np.degrees(np.arccos(np.clip(T[2, 2], -1.0, 1.0))))
        knocked = not _flat(name) and tilt > KNOCKED_TILT_DEG
        out[key] = ObjectState(key, name, tuple(map(float, p)), on_tray, fallen, knocked)
    return out


def score_trial(before: dict[str, ObjectState], after: dict[str, ObjectState], grasp_xyz: np.ndarray):
    """(success, key, reason) of one trial from the table before and after it."""
    placed = [k for k, s in after.items() if s.on_tray and before[k].on_table]
    broke = [k for k, s in after.items() if before[k].on_table and (s.fallen or (s.knocked_over and not s.on_tray))
             and not (before[k].knocked_over and not s.fallen)]  # fmt: skip
    if placed:
        key = placed[0]
    else:  # scored on the object nearest the grasp (within 10 cm on the table), else on none
        near = sorted((float(np.linalg.norm(np.array(s.position[:2]) - grasp_xyz[:2])), k)
                      for k, s in before.items() if s.on_table)  # fmt: skip
        key = near[0][1] if near and near[0][0] < 0.10 else ""
    if placed and not broke:
        return True, key, "on the tray"
    why = []
    if not placed:
        why.append("no object reached the tray")
    if broke:
        why.append("knocked over or off the table: " + ", ".join(broke))
    return False, key, "; ".join(why)
