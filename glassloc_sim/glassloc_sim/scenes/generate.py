"""Random tabletop clutter: 2-4 objects, separated or minor overlapping, settled by dropping in pybullet."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from glassloc_sim.glassware import OBJECT_NAMES, make_object
from glassloc_sim.scenes.spec import ObjectSpec, Pose, SceneSpec, SceneSpecError, TableSpec


def settle(spec: SceneSpec, *, seconds: float = 2.0, drop_height: float = 0.01) -> tuple[SceneSpec, float]:
    """Drop every object from ``drop_height`` above its pose onto the table in pybullet and record resting poses.

    Returns the settled spec and the largest object speed (m/s) at the end (a rest check for callers).
    """
    import pybullet as p

    c = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(1.0 / 240.0, physicsClientId=c)
        Tt = spec.table.pose.matrix()
        sx, sy = spec.table.size_xy
        top = p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, 0.015], physicsClientId=c)
        q_t = Rotation.from_matrix(Tt[:3, :3]).as_quat()
        p.createMultiBody(
            0, top, basePosition=(Tt @ [0, 0, -0.015, 1])[:3].tolist(), baseOrientation=q_t.tolist(), physicsClientId=c
        )
        bodies = []
        for o in spec.objects:
            pos = np.array(o.pose.position) + Tt[:3, 2] * drop_height
            bodies.append(make_object(o.name).load_into_pybullet(c, pos, o.pose.quaternion_xyzw))
        for b in bodies:
            p.changeDynamics(b, -1, lateralFriction=0.6, physicsClientId=c)
        for _ in range(int(seconds * 240)):
            p.stepSimulation(physicsClientId=c)
        speed = 0.0
        settled = []
        for o, b in zip(spec.objects, bodies, strict=True):
            # pybullet reports the centre-of-mass frame; recover the object (URDF link) frame.
            com_pos, com_q = p.getBasePositionAndOrientation(b, physicsClientId=c)
            local = p.getDynamicsInfo(b, -1, physicsClientId=c)[3]
            R = Rotation.from_quat(com_q)
            link_pos = np.array(com_pos) - R.apply(local)
            v, _ = p.getBaseVelocity(b, physicsClientId=c)
            speed = max(speed, float(np.linalg.norm(v)))
            settled.append(ObjectSpec(o.name, Pose(tuple(link_pos), tuple(R.as_quat())), o.id))
    finally:
        p.disconnect(c)
    out = SceneSpec(spec.name, settled, spec.table, spec.tray, spec.lighting, spec.seed, list(spec.viewpoints))
    return out, speed


def random_clutter(
    seed: int,
    *,
    num_objects: int | None = None,
    names: list[str] | None = None,
    region_xy: tuple[float, float] = (0.30, 0.24),
    overlap: float = 0.15,
    name: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> SceneSpec:
    """Generate a settled clutter scene: 2-4 objects drawn from the five, in a region at the table centre.

    Footprint circles may overlap by at most ``overlap`` of the smaller radius ("separated and minor
    overlapping", as in the paper); cups stand upright with random yaw (a cup may lean on a neighbour after
    settling), the spoon lies flat.
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 5)) if num_objects is None else int(num_objects)
    if not 1 <= n <= 6:
        raise SceneSpecError(f"num_objects must be in 1..6, got {n}")
    chosen = list(names) if names is not None else list(rng.choice(OBJECT_NAMES, size=n, replace=n > 5))
    radii = [make_object(k).radius for k in chosen]
    placed: list[tuple[float, float, float]] = []
    for k, r in zip(chosen, radii, strict=True):
        for _ in range(500):
            x, y = (rng.random(2) - 0.5) * np.array(region_xy)
            ok = all(np.hypot(x - px, y - py) >= r + pr - overlap * min(r, pr) for px, py, pr in placed)
            if ok:
                break
        else:
            raise SceneSpecError(f"could not place {k} without heavy overlap in region {region_xy}")
        placed.append((x, y, r if k != "spoon" else 0.5 * r))
    objs = []
    for i, (k, (x, y, _)) in enumerate(zip(chosen, placed, strict=True)):
        yaw = rng.uniform(-np.pi, np.pi)
        q = Rotation.from_euler("z", yaw).as_quat()
        objs.append(ObjectSpec(k, Pose((x, y, 0.0005), tuple(q)), i + 1))
    spec = SceneSpec(name or f"clutter_{seed}", objs, TableSpec(texture_seed=seed), seed=seed)
    if progress:
        progress(f"settling {n} objects in pybullet")
    settled, _ = settle(spec)
    ground_objects(settled)
    return settled


def ground_objects(spec: SceneSpec, *, clearance: float = 1e-4, max_shift: float = 2e-3) -> None:
    """Remove pybullet's collision margin (about 1 mm of floating) and leave ``clearance`` to the table top.

    Objects whose lowest point is within ``max_shift`` of the table are moved along the table normal so that it is
    exactly ``clearance`` above (no coplanar glass/table faces in rendering); others (leaning) keep their pose.
    """
    Tt = spec.table.pose.matrix()
    n, p0 = Tt[:3, 2], Tt[:3, 3]
    for o in spec.objects:
        T = o.pose.matrix()
        v = make_object(o.name).vertices @ T[:3, :3].T + T[:3, 3]
        gap = float(((v - p0) @ n).min())
        if gap - clearance < max_shift:
            o.pose = Pose(tuple(np.array(o.pose.position) - n * (gap - clearance)), o.pose.quaternion_xyzw)
