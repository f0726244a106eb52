"""One pick-and-place planning path for the executor node and the simulator (ROS-free).

:func:`plan_tray_pick` is what both the ``arm_executor`` node and ``glassloc_sim.bridge.pick`` call: it builds the
collision scene (table, the tray's five boxes, every object on the table except the target), picks the target
object (given, found near the grasp, or an unknown object's stand-in cylinder), attaches it to the gripper from the
lift to the release (:meth:`~glassloc_ros.arm.grasp_plan.GraspPlanner.plan_pick_place`), lists reachable tray
release poses (:func:`~glassloc_ros.arm.place.tray_place_candidates`) and uses the planner's via-point fallbacks.
Only the source of the scene differs: the node's parameter boxes (a real robot), optionally plus ground-truth object
shapes from the simulator; the simulator's own ``scene_obstacles``.

Objects are their bounding shapes (:class:`~glassloc_ros.arm.kinematics.Obstacle`: a vertical cylinder for cups, a
gravity-aligned box for the flat spoon) in base_link; the held object's footprint for the place candidates is
sampled from that shape (:func:`shape_points`), so both callers see the same numbers.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from glassloc_ros.arm.grasp_plan import GraspPlan, GraspPlanner, GraspPlanStatus
from glassloc_ros.arm.kinematics import ArmInputError, Obstacle, check_pose
from glassloc_ros.arm.place import PLACE_STEP_M, PLACE_YAWS_DEG, release_yaws, tray_place_candidates
from glassloc_ros.geometry import tray_parts, yaw_transform

#: Objects whose bounding shape is lower than this (m) are flat (the spoon): held from above, released tilted if
#: needed, with a lower gripper force.
FLAT_HEIGHT_M = 0.03

#: A shape counts as upright (the prism of its footprint) when its own z axis is within 1 degree of vertical.
UPRIGHT_COS = float(np.cos(np.radians(1.0)))

#: Gripper force (N per finger) for flat thin-walled objects: pybullet's convex pieces of the 2.5 mm spoon are
#: squeezed through by 40 N (the default); 15 N holds the 6 g spoon.
FLAT_GRIPPER_FORCE_N = 15.0

#: Tilts (degrees) allowed when releasing a flat object held from above (see glassloc_ros.arm.place).
FLAT_PLACE_TILTS_DEG = (0.0, 30.0, 45.0, 60.0, 75.0)

#: Turns (degrees) about the vertical allowed when releasing a flat object. Upright objects (glassware rests on the
#: tray floor the same way turned) get glassloc_ros.arm.place.PLACE_YAWS_DEG, a 45-degree grid. A flat object
#: lies on the floor the same way turned too, and the tilts (about the fixed horizontal axis across the
#: robot-to-tray direction, after the turn) still tip the hand away from the robot. Held from above, a turn only
#: rolls the hand about its approach and turns the footprint: these four lay the object's long axis in the four
#: 45-degree directions. A half turn more gives the hand orientations of the planner's flipped grasp (half a turn
#: about the approach) and only puts the handle on the other side, so those are left out: with five tilts each
#: turn adds about 40 candidates (about 1.4 s per planning pass of a refused grasp).
FLAT_PLACE_YAWS_DEG = (0.0, 45.0, -45.0, 90.0)


class PlaceOrder(enum.Enum):
    """Order of the tray release positions tried.

    ``CENTRE``: nearest the tray centre first (a single object lands in the middle). ``PACK``: far and lateral
    positions first (the tray corners away from the robot, then inwards), so each placed object leaves the
    easier near positions to the next one; used when clearing a cluttered table.
    """

    CENTRE = "centre"
    PACK = "pack"


@dataclass(frozen=True)
class TrayModel:
    """An open tray: floor and four walls. ``T_base_tray`` is the centre of its bottom face (z up), ``size``
    the outer (x, y, wall height) in that frame, ``wall_m`` floor and wall thickness (metres)."""

    T_base_tray: np.ndarray
    size: tuple[float, float, float] = (0.25, 0.35, 0.04)
    wall_m: float = 0.006

    def __post_init__(self) -> None:
        check_pose(self.T_base_tray, "tray pose")
        sx, sy, sz = (float(v) for v in self.size)
        if not (self.wall_m > 0 and sx > 2 * self.wall_m and sy > 2 * self.wall_m and sz >= self.wall_m):
            raise ArmInputError(f"tray size {self.size} must exceed twice its wall ({self.wall_m} m) in x and y")

    def boxes(self) -> list[Obstacle]:
        """The floor and the four walls as boxes ``tray_0`` .. ``tray_4`` (base_link)."""
        parts = tray_parts(self.size, self.wall_m)
        out = []
        for k, (size, centre) in enumerate(parts):
            T = np.asarray(self.T_base_tray, dtype=np.float64).copy()
            T[:3, 3] = (T @ np.array([*centre, 1.0]))[:3]
            out.append(Obstacle(f"tray_{k}", "box", tuple(float(v) for v in size), T))
        return out

    def contains(self, p_base: np.ndarray, *, above_floor_m: float = 0.03) -> bool:
        """Whether point ``p_base`` (3,) lies inside the tray's footprint, at most ``above_floor_m`` above it."""
        p = np.linalg.inv(self.T_base_tray) @ np.append(np.asarray(p_base, dtype=np.float64)[:3], 1.0)
        return bool(abs(p[0]) < self.size[0] / 2 and abs(p[1]) < self.size[1] / 2 and -0.01 < p[2] < above_floor_m)


def fixed_scene(params: Mapping[str, Any]) -> tuple[Obstacle, TrayModel, float]:
    """The table box, the tray and the table top's height (base_link) from the arm executor's parameters
    ``table_center_xyz``, ``table_size_xyz``, ``tray_center_xyz``, ``tray_size_xyz``, ``tray_wall_m``,
    ``tray_yaw`` (defaults: :meth:`glassloc_ros.world.World.executor_scene`)."""
    T_table = np.eye(4)
    T_table[:3, 3] = [float(v) for v in params["table_center_xyz"]]
    size = tuple(float(v) for v in params["table_size_xyz"])
    T_tray = yaw_transform(float(params["tray_yaw"]), [float(v) for v in params["tray_center_xyz"]])
    tray = TrayModel(T_tray, tuple(float(v) for v in params["tray_size_xyz"]), float(params["tray_wall_m"]))
    return Obstacle("table", "box", size, T_table), tray, float(T_table[2, 3] + size[2] / 2)


@dataclass
class PickScene:
    """What a pick plans against (base_link): fixed obstacles (table, ...), the tray, the objects by key."""

    static: list[Obstacle]
    tray: TrayModel | None
    table_top_z: float
    objects: dict[str, Obstacle] = field(default_factory=dict)


@dataclass
class PickPlan:
    """A :class:`GraspPlan` plus what it was planned for: the target (key or ``None`` for an unknown object),
    whether it was treated as flat, and the number of release candidates offered."""

    plan: GraspPlan
    target_key: str | None
    target: Obstacle | None
    flat: bool
    n_places: int

    @property
    def success(self) -> bool:
        return self.plan.success

    def released(self, kin, T_base_grasp: np.ndarray, name: str) -> list[Obstacle]:
        """The held object's shape (``target``) where this plan releases it, as a one-item list: moved with the
        grasp from ``T_base_grasp`` to the grasp frame at the end of the ``place`` stage (``kin``'s forward
        kinematics); [] without a target or a place stage. What a later pick must not release onto."""
        place = [s for s in self.plan.stages if s.name == "place" and s.trajectory is not None]
        if self.target is None or not place:
            return []
        G = kin.frame_pose(place[-1].trajectory.positions[-1], "grasp_link")
        T = G @ np.linalg.inv(T_base_grasp) @ self.target.T_base_obj
        return [Obstacle(name, self.target.kind, self.target.size, T)]


def shape_points(ob: Obstacle, *, n: int = 16) -> np.ndarray:
    """(N, 3) points on the surface of an obstacle's shape (base_link): the two end circles of a cylinder
    (``n`` points each), the 8 corners of a box, 6 extreme points of a sphere. Enough for footprint and
    lowest-point checks of convex shapes."""
    T = np.asarray(ob.T_base_obj, dtype=np.float64)
    if ob.kind == "cylinder":
        r, h = (float(v) for v in ob.size)
        a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        ring = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], axis=1)
        off = np.array([0.0, 0.0, h / 2])
        local = np.concatenate([ring - off, ring + off])
    elif ob.kind == "box":
        half = np.asarray(ob.size, dtype=np.float64) / 2
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    else:
        r = float(ob.size[0])
        local = np.concatenate([np.eye(3) * r, -np.eye(3) * r])
    return local @ T[:3, :3].T + T[:3, 3]


def vertical_extent(ob: Obstacle) -> tuple[float, float]:
    """(lowest, highest) z of the shape in base_link."""
    z = shape_points(ob)[:, 2]
    return float(z.min()), float(z.max())


def _prism(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(convex hull of the x-y footprint in mm, float32; lowest z; highest z) of shape points (base_link)."""
    import cv2

    hull = cv2.convexHull(np.ascontiguousarray(points[:, :2] * 1000.0, dtype=np.float32))
    return hull, float(points[:, 2].min()), float(points[:, 2].max())


def _upright(T: np.ndarray) -> bool:
    """Whether a shape's own z axis is vertical: then it is the prism of its footprint and height."""
    return abs(float(np.asarray(T)[2, 2])) > UPRIGHT_COS


def releases_clear_of(
    places: Sequence[np.ndarray], T_base_grasp: np.ndarray, target: Obstacle, others: Sequence[Obstacle]
) -> list[np.ndarray]:
    """The release poses at which the held ``target`` (grasped at ``T_base_grasp``) overlaps none of ``others``.

    Only certain overlaps are dropped: both shapes upright (their own z vertical, so each is the prism of its
    footprint over its height; a cylinder's footprint is the polygon inscribed in it), with footprints sharing
    more than 1 mm^2 and heights more than 0.1 mm. Such a release collides in the ``place`` stage whatever the
    arm does, so planning it only spends time; the order of the rest is kept. Tilted shapes are always kept.
    """
    import cv2

    solid = [_prism(shape_points(ob)) for ob in others if _upright(ob.T_base_obj)]
    if not solid:
        return list(places)
    G_inv = np.linalg.inv(T_base_grasp)
    local = shape_points(target) @ G_inv[:3, :3].T + G_inv[:3, 3]  # the held shape's points, grasp_link
    T_obj_grasp = G_inv @ np.asarray(target.T_base_obj)
    keep = []
    for P in places:
        if not _upright(P @ T_obj_grasp):
            keep.append(P)
            continue
        hull, lo, hi = _prism(local @ P[:3, :3].T + P[:3, 3])
        if not any(
            min(hi, o_hi) - max(lo, o_lo) > 1e-4 and cv2.intersectConvexConvex(hull, o_hull)[0] > 1.0
            for o_hull, o_lo, o_hi in solid
        ):
            keep.append(P)
    return keep


def find_target(objects: Mapping[str, Obstacle], T_base_grasp: np.ndarray, *, max_gap_m: float = 0.03) -> str | None:
    """Key of the object a grasp is on: the one whose shape is nearest the grasp point (pad centre) within
    ``max_gap_m`` (the pads span the object, so the point is inside or just outside it), else None."""
    p = check_pose(T_base_grasp, "grasp pose")[:3, 3]
    best, best_d = None, max_gap_m
    for key, ob in objects.items():
        local = np.linalg.inv(np.asarray(ob.T_base_obj)) @ np.append(p, 1.0)
        if ob.kind == "cylinder":
            r, h = ob.size
            d_r = max(0.0, float(np.hypot(local[0], local[1])) - r)
            d_z = max(0.0, abs(float(local[2])) - h / 2)
            d = float(np.hypot(d_r, d_z))
        elif ob.kind == "box":
            d = float(np.linalg.norm(np.maximum(np.abs(local[:3]) - np.asarray(ob.size) / 2, 0.0)))
        else:
            d = max(0.0, float(np.linalg.norm(local[:3])) - ob.size[0])
        if d <= best_d:
            best, best_d = key, d
    return best


def unknown_object(T_base_grasp: np.ndarray, width_m: float, table_top_z: float, *, above_m: float = 0.02) -> Obstacle:
    """Stand-in for an object of unknown shape held by a grasp: an upright cylinder of the grasp width's diameter
    around the pad centre, from the table top to ``above_m`` above the grasp point."""
    p = check_pose(T_base_grasp, "grasp pose")[:3, 3]
    top = float(p[2]) + above_m
    h = max(top - table_top_z, 0.01)
    T = np.eye(4)
    T[:3, 3] = [p[0], p[1], top - h / 2]
    return Obstacle("target", "cylinder", (max(width_m / 2, 0.005), h), T)


def place_yaws(T_base_grasp: np.ndarray, T_base_tray: np.ndarray, *, flat: bool) -> tuple[float, ...]:
    """Turns (degrees) for the tray release candidates of a grasp: :data:`FLAT_PLACE_YAWS_DEG` or
    :data:`PLACE_YAWS_DEG`, ordered (0 first) and trimmed by :func:`~glassloc_ros.arm.place.release_yaws`."""
    return release_yaws(T_base_grasp, T_base_tray, FLAT_PLACE_YAWS_DEG if flat else PLACE_YAWS_DEG)


def plan_tray_pick(
    planner: GraspPlanner,
    q_current: np.ndarray,
    T_base_grasp: np.ndarray,
    width_m: float,
    scene: PickScene,
    *,
    target_key: str | None = None,
    find: bool = True,
    place: np.ndarray | None = None,
    order: PlaceOrder = PlaceOrder.CENTRE,
    drop_m: float = 0.01,
    rng: np.random.Generator | None = None,
    unknown_above_m: float = 0.02,
    place_yaws_deg: Sequence[float] | None = None,
    place_step_m: float = PLACE_STEP_M,
    should_stop: Callable[[], bool] | None = None,
) -> PickPlan:
    """Plan picking the object at ``T_base_grasp`` (grasp_link, base_link) and releasing it in the tray.

    Parameters
    ----------
    planner
        Its kinematics' obstacles are replaced by the scene (and restored afterwards).
    target_key
        The object to pick (a key of ``scene.objects``); None: the object nearest the grasp (if ``find``), else
        an unknown object (:func:`unknown_object`).
    place
        An explicit release pose (grasp_link, base_link) instead of the tray candidates.
    order
        Order of the tray candidates (:class:`PlaceOrder`).
    place_yaws_deg
        Turns (degrees) about the vertical the held object may be released with
        (:func:`~glassloc_ros.arm.place.release_yaws` orders them and drops those pointing the hand back at the
        robot); None: :func:`place_yaws` (the default sets for upright and flat objects); ``(0.0,)``: keep the
        grasp's heading.
    place_step_m
        Spacing of the tray release positions (``step_m`` of
        :func:`~glassloc_ros.arm.place.tray_place_candidates`).
    should_stop
        Called throughout the planning (before every IK attempt, place candidate, line point and collision
        sample); when it returns True the planning ends with
        :class:`~glassloc_ros.arm.kinematics.PlanningCanceledError` (a cancel request: nothing was planned).

    Returns
    -------
    PickPlan
        Failures (nothing fits, unreachable, collision, limits) are values with a reason.

    Raises
    ------
    PlanningCanceledError
        ``should_stop`` returned True.
    """
    T_base_grasp = check_pose(T_base_grasp, "grasp pose")
    if target_key is None and find:
        target_key = find_target(scene.objects, T_base_grasp)
    if target_key is not None:
        if target_key not in scene.objects:
            raise ArmInputError(f"no object {target_key!r} in the scene; have {sorted(scene.objects)}")
        target = scene.objects[target_key]
    else:
        target = unknown_object(T_base_grasp, width_m, scene.table_top_z, above_m=unknown_above_m)
    lo, hi = vertical_extent(target)
    flat = target_key is not None and hi - lo < FLAT_HEIGHT_M
    others = [ob for key, ob in scene.objects.items() if key != target_key]
    if place is not None:
        places = [check_pose(place, "place pose")]
    elif scene.tray is None:
        raise ArmInputError("no tray in the scene and no place pose given")
    else:
        G_inv = np.linalg.inv(T_base_grasp)
        pts = shape_points(target) @ G_inv[:3, :3].T + G_inv[:3, 3]
        tray = scene.tray
        if place_yaws_deg is None:
            yaws = place_yaws(T_base_grasp, tray.T_base_tray, flat=flat)
        else:
            yaws = release_yaws(T_base_grasp, tray.T_base_tray, place_yaws_deg)
        places = tray_place_candidates(
            T_base_grasp, tray.T_base_tray, tray.size, pts, wall_m=tray.wall_m, drop_m=drop_m,
            tilts_deg=FLAT_PLACE_TILTS_DEG if flat else (0.0,), pack=order is PlaceOrder.PACK,
            yaws_deg=yaws, step_m=place_step_m,
        )  # fmt: skip
        n_fit = len(places)
        places = releases_clear_of(places, T_base_grasp, target, others)
        if n_fit and not places:
            why = f"all {n_fit} release positions overlap an object already there"
            fail = GraspPlan(GraspPlanStatus.COLLISION, reason=why, failed_stage="place")
            return PickPlan(fail, target_key, target, flat, 0)
    if not places:
        why = "the object does not fit in the tray"
        fail = GraspPlan(GraspPlanStatus.UNREACHABLE, reason=why, failed_stage="place")
        return PickPlan(fail, target_key, target, flat, 0)
    static = list(scene.static) + (scene.tray.boxes() if scene.tray is not None else [])
    if flat and planner.config.gripper_force_n > FLAT_GRIPPER_FORCE_N:
        planner = GraspPlanner(
            planner.kin, planner.limits, dataclasses.replace(planner.config, gripper_force_n=FLAT_GRIPPER_FORCE_N)
        )
    kin = planner.kin
    saved, attached = list(kin.obstacles), kin.attached
    try:
        kin.set_obstacles([*static, *others])
        kin.attach(None)
        plan = planner.plan_pick_place(
            q_current, T_base_grasp, places, width_m=width_m, rng=rng, target=target, should_stop=should_stop
        )
    finally:
        kin.set_obstacles(saved)
        kin.attach(attached)
    return PickPlan(plan, target_key, target, flat, len(places))
