"""Grasp candidate sampling (GlassLoc Algorithm 1 step 2), restricted to a workspace box, table-collision free.

``sample_uniform`` is the paper's sampler: positions uniform in the workspace box, orientations uniform on SO(3).
``sample_seeded`` is a GPG-like sampler (ten Pas et al.; an author's page says GlassLoc's candidates came from
GPG): it seeds at voxels drawn in proportion to their likelihood, takes the local surface normal as the
direction of least spread of the likelihood-weighted neighbourhood (weighted PCA) and the object axis as the
direction of most spread, approaches against the normal (pointing into the local mass, and downwards when the
sign is ambiguous), closes across the axis, rotates about the approach by a random angle from a small set, and
pushes the grasp centre up to half the opening along the approach so the fingers can straddle the object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from glassloc_ros.grasp.errors import GraspInputError
from glassloc_ros.grasp.gripper import GripperGeometry, table_collision
from glassloc_ros.grasp.volume import LikelihoodVolume


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box (world frame, metres) the grasp centres must lie in, and the table plane below it.

    ``max_approach_elevation_rad`` (None = any approach) bounds the angle between the approach axis (grasp x) and
    the horizontal (world xy) plane: pi/2 allows everything, 0 only horizontal side grasps. The simulator's
    positive training grasps are all side grasps (docs/grasp.md), so outside such a bound the classifier's score
    is an extrapolation.

    ``approach_origin_xy`` and ``max_approach_azimuth_rad`` (both None = off; give both or neither) keep grasps the
    arm can approach from where it stands: the approach axis' horizontal heading (grasp x projected on world xy)
    must lie within ``max_approach_azimuth_rad`` of the heading from ``approach_origin_xy`` (world xy, metres: the
    robot base) to the grasp centre, i.e. the gripper points away from the robot. A grasp from the far side of an
    object points back at the robot and puts its pregrasp beyond the object, out of the arm's reach. Approaches
    within ``vertical_tolerance_rad`` of vertical have no meaningful heading and pass, as does a grasp centred
    on the origin itself.

    ``approach_clearance_m`` (0 = off; needs the table) also keeps the gripper clear of the table when it is moved
    back by that distance along the approach axis: the executor comes in straight from a pre-grasp pose
    (``GraspPlanConfig.pregrasp_distance_m``, 0.10 m), so a grasp approached from below the table plane, whose
    grasp pose alone clears the table, can never be reached. The swept boxes are convex in the offset, so the two
    ends decide.
    """

    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]
    table_height_m: float | None = None
    table_margin_m: float = 0.005
    max_approach_elevation_rad: float | None = None
    approach_origin_xy: tuple[float, float] | None = None
    max_approach_azimuth_rad: float | None = None
    vertical_tolerance_rad: float = 0.1
    approach_clearance_m: float = 0.0

    def __post_init__(self) -> None:
        lo = np.asarray(self.box_min, dtype=np.float64)
        hi = np.asarray(self.box_max, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise GraspInputError(f"workspace box must be two finite 3-vectors, got {self.box_min}, {self.box_max}")
        if not np.all(hi > lo):
            raise GraspInputError(f"workspace box needs min < max on every axis, got {lo.tolist()}, {hi.tolist()}")
        if self.table_height_m is not None and not np.isfinite(self.table_height_m):
            raise GraspInputError("table_height_m must be finite")
        e = self.max_approach_elevation_rad
        if e is not None and not (0.0 <= e <= np.pi / 2):
            raise GraspInputError(f"max_approach_elevation_rad must be in [0, pi/2] (or None), got {e}")
        origin, a = self.approach_origin_xy, self.max_approach_azimuth_rad
        if (origin is None) != (a is None):
            raise GraspInputError(
                "the approach azimuth constraint needs both approach_origin_xy and max_approach_azimuth_rad "
                f"(or neither), got {origin} and {a}"
            )
        if origin is not None:
            o = np.asarray(origin, dtype=np.float64)
            if o.shape != (2,) or not np.all(np.isfinite(o)):
                raise GraspInputError(f"approach_origin_xy must be two finite numbers (world x, y), got {origin}")
            if not (a is not None and 0.0 < a <= np.pi):
                raise GraspInputError(f"max_approach_azimuth_rad must be in (0, pi] (or None), got {a}")
            object.__setattr__(self, "approach_origin_xy", (float(o[0]), float(o[1])))
        c = self.approach_clearance_m
        if not (np.isfinite(c) and c >= 0.0):
            raise GraspInputError(f"approach_clearance_m must be finite and >= 0, got {c}")
        v = self.vertical_tolerance_rad
        if not (0.0 <= v <= np.pi / 2):
            raise GraspInputError(f"vertical_tolerance_rad must be in [0, pi/2], got {v}")
        object.__setattr__(self, "box_min", tuple(lo.tolist()))
        object.__setattr__(self, "box_max", tuple(hi.tolist()))

    @classmethod
    def around(
        cls,
        volume: LikelihoodVolume,
        *,
        table_height_m: float | None = None,
        max_approach_elevation_rad: float | None = None,
        approach_origin_xy: tuple[float, float] | None = None,
        max_approach_azimuth_rad: float | None = None,
        approach_clearance_m: float = 0.0,
    ) -> Workspace:
        """The volume's own bounding box."""
        lo, hi = volume.bounds_world()
        return cls(
            tuple(lo),
            tuple(hi),
            table_height_m,
            max_approach_elevation_rad=max_approach_elevation_rad,
            approach_origin_xy=approach_origin_xy,
            max_approach_azimuth_rad=max_approach_azimuth_rad,
            approach_clearance_m=approach_clearance_m,
        )

    def contains(self, p: np.ndarray) -> np.ndarray:
        """(N, 3) points -> (N,) bool inside the box."""
        p = np.asarray(p)
        return np.all((p >= np.array(self.box_min)) & (p <= np.array(self.box_max)), axis=-1)

    def approach_azimuth_ok(self, T_world_grasp: np.ndarray) -> np.ndarray:
        """(N, 4, 4) poses -> (N,) bool: approach heading within ``max_approach_azimuth_rad`` of the heading from
        ``approach_origin_xy`` to the grasp centre (all True when the constraint is off)."""
        T = np.asarray(T_world_grasp)
        if self.approach_origin_xy is None or self.max_approach_azimuth_rad is None:
            return np.ones(len(T), dtype=bool)
        heading = T[:, :2, 0]  # approach axis, horizontal part (norm = cos(elevation))
        outward = T[:, :2, 3] - np.asarray(self.approach_origin_xy)
        h_norm = np.linalg.norm(heading, axis=1)
        o_norm = np.linalg.norm(outward, axis=1)
        free = (h_norm <= np.sin(self.vertical_tolerance_rad) + 1e-12) | (o_norm < 1e-9)
        cos_angle = np.sum(heading * outward, axis=1) / np.maximum(h_norm * o_norm, 1e-300)
        return free | (cos_angle >= np.cos(self.max_approach_azimuth_rad) - 1e-12)

    def valid(self, T_world_grasp: np.ndarray, gripper: GripperGeometry) -> np.ndarray:
        """(N, 4, 4) poses -> (N,) bool: centre in the box, gripper clear of the table (also at the approach
        clearance behind the grasp), approach within the elevation and azimuth bounds."""
        ok = self.contains(T_world_grasp[:, :3, 3])
        if self.max_approach_elevation_rad is not None:
            ok &= np.abs(T_world_grasp[:, 2, 0]) <= np.sin(self.max_approach_elevation_rad) + 1e-12
        if self.approach_origin_xy is not None:
            ok &= self.approach_azimuth_ok(T_world_grasp)
        if self.table_height_m is not None:
            ok &= ~table_collision(
                T_world_grasp, gripper, table_height_m=self.table_height_m, margin_m=self.table_margin_m
            )
            if self.approach_clearance_m > 0.0:
                T_back = np.array(T_world_grasp, dtype=np.float64, copy=True)
                T_back[:, :3, 3] -= self.approach_clearance_m * T_back[:, :3, 0]
                ok &= ~table_collision(
                    T_back, gripper, table_height_m=self.table_height_m, margin_m=self.table_margin_m
                )
        return ok


def poses_from(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations and (N, 3) translations -> (N, 4, 4)."""
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    return T


def _keep_valid(T: np.ndarray, workspace: Workspace, gripper: GripperGeometry) -> np.ndarray:
    return T[workspace.valid(T, gripper)] if len(T) else T


def sample_uniform(
    count: int,
    workspace: Workspace,
    *,
    rng: np.random.Generator,
    gripper: GripperGeometry | None = None,
    max_rounds: int = 50,
) -> np.ndarray:
    """``count`` poses, centres uniform in the box and rotations uniform on SO(3), rejecting table collisions.

    Returns (M, 4, 4) with M = count unless rejection could not fill it in ``max_rounds`` rounds.
    """
    if count < 0:
        raise GraspInputError(f"count must be >= 0, got {count}")
    gripper = gripper or GripperGeometry()
    lo, hi = np.array(workspace.box_min), np.array(workspace.box_max)
    out: list[np.ndarray] = []
    have = 0
    for _ in range(max_rounds):
        if have >= count:
            break
        n = max(2 * (count - have), 8)
        t = rng.uniform(lo, hi, size=(n, 3))
        R = Rotation.random(n, random_state=rng).as_matrix()
        T = _keep_valid(poses_from(R, t), workspace, gripper)
        out.append(T)
        have += len(T)
    return np.concatenate(out)[:count] if out else np.zeros((0, 4, 4))


def _orthonormal(x: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Rotation matrices with columns (x, y, z): x given, z = hint made orthogonal to x, y = z cross x."""
    z = hint - np.sum(hint * x, axis=-1, keepdims=True) * x
    bad = np.linalg.norm(z, axis=-1) < 1e-6
    if np.any(bad):  # hint parallel to x: any perpendicular
        alt = np.where(np.abs(x[bad, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        z[bad] = alt - np.sum(alt * x[bad], axis=-1, keepdims=True) * x[bad]
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def _in_workspace(volume: LikelihoodVolume, workspace: Workspace, flat: np.ndarray) -> np.ndarray:
    """(n,) bool: the centres of the voxels with flat indices ``flat`` lie in the workspace box.

    On a grid whose rotation is the identity (the DLV builder's boxes) the test is per axis, on the X + Y + Z
    voxel coordinates, and gives the same answer as testing every centre (a product with an exact identity adds
    only exact zeros); otherwise every centre is computed.
    """
    if len(flat) == 0:
        return np.zeros(0, dtype=bool)
    idx = np.unravel_index(flat, volume.shape)
    if not np.array_equal(volume.T_world_grid[:3, :3], np.eye(3)):
        return workspace.contains(volume.index_to_world(np.stack(idx, axis=-1)))
    t = volume.T_world_grid[:3, 3]
    ok = np.ones(len(flat), dtype=bool)
    for axis in range(3):
        c = np.arange(volume.shape[axis], dtype=np.float64) * volume.voxel_size_m + t[axis]
        ok &= ((c >= workspace.box_min[axis]) & (c <= workspace.box_max[axis]))[idx[axis]]
    return ok


def _neighbour_weights(padded: np.ndarray, r: int, seed_idx: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """(n, K) likelihoods at the K voxel offsets ``offs`` (K, 3), |offset| <= ``r``, of the n seed voxels
    ``seed_idx`` (n, 3), 0 outside the volume: ``padded`` is the volume with ``r`` zeros on every side, so this
    is one flat gather, with no clipping or inside test."""
    steps = offs @ np.array([padded.shape[1] * padded.shape[2], padded.shape[2], 1])
    return padded.ravel()[np.ravel_multi_index((seed_idx + r).T, padded.shape)[:, None] + steps[None]]


def _weighted_moments(w: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (n, 3) and covariance (n, 3, 3) of the K offsets ``d`` (K, 3) under each row of ``w`` (n, K).

    The centred form sum_k w_k (d_k - mean)(d_k - mean)^T / sum_k w_k as one batched (n, 3, K) @ (n, K, 3) matrix
    product (the same values as the einsum, to float rounding, at a sixth of its time here).
    """
    wsum = np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    mean = w @ d / wsum
    dc = d - mean[:, None]  # (n, K, 3)
    return mean, (w[:, None, :] * dc.transpose(0, 2, 1)) @ dc / wsum[..., None]


def sample_seeded(
    count: int,
    volume: LikelihoodVolume,
    workspace: Workspace,
    *,
    rng: np.random.Generator,
    gripper: GripperGeometry | None = None,
    neighbourhood_m: float = 0.015,
    min_likelihood: float = 0.3,
    relative_likelihood: float = 0.3,
    roll_angles: tuple[float, ...] = (0.0, np.pi / 4, -np.pi / 4, np.pi / 2),
    max_rounds: int = 20,
) -> np.ndarray:
    """GPG-like candidates seeded at high-likelihood voxels (see the module docstring); (M, 4, 4), M <= count.

    Seeds are voxels >= min(``min_likelihood``, ``relative_likelihood`` x the volume's maximum): DLVs from the
    builder peak at a few hundredths (eq. 1 sums eq. 3 values that spread over ~100 depths), where an absolute
    0.3 would leave no seed at all.
    """
    if count < 0:
        raise GraspInputError(f"count must be >= 0, got {count}")
    gripper = gripper or GripperGeometry()
    data = volume.data
    peak = float(data.max()) if data.size else 0.0
    if peak <= 0:
        return np.zeros((0, 4, 4))
    flat = np.flatnonzero(data.ravel() >= min(min_likelihood, relative_likelihood * peak))
    flat = flat[_in_workspace(volume, workspace, flat)]
    if len(flat) == 0:
        return np.zeros((0, 4, 4))
    weights = data.ravel()[flat].astype(np.float64)
    weights /= weights.sum()
    r = max(1, round(float(neighbourhood_m) / volume.voxel_size_m))
    offs = np.stack(np.meshgrid(*[np.arange(-r, r + 1)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    offs = offs[np.linalg.norm(offs, axis=1) <= r]
    d = offs.astype(np.float64) * volume.voxel_size_m  # (K, 3) grid-frame offsets
    padded = np.pad(data, r)  # zeros around: a neighbour outside the volume weighs 0
    out: list[np.ndarray] = []
    have = 0
    for _ in range(max_rounds):
        if have >= count:
            break
        n = max(2 * (count - have), 8)
        pick = rng.choice(len(flat), size=n, p=weights)
        seed_idx = np.stack(np.unravel_index(flat[pick], data.shape), axis=-1)  # (n, 3)
        w = _neighbour_weights(padded, r, seed_idx, offs)  # (n, K)
        mean, cov = _weighted_moments(w, d)
        _, evec = np.linalg.eigh(cov)  # ascending eigenvalues
        Rg = volume.T_world_grid[:3, :3]
        normal = evec[:, :, 0] @ Rg.T
        axis = evec[:, :, 2] @ Rg.T
        into_mass = mean @ Rg.T  # from the seed towards the local likelihood mass
        s = np.sign(np.sum(normal * into_mass, axis=1))
        s = np.where(np.abs(np.sum(normal * into_mass, axis=1)) < 1e-9, -np.sign(normal[:, 2] + 1e-12), s)
        approach = normal * s[:, None]
        R = _orthonormal(approach, np.cross(approach, axis))
        roll = rng.choice(np.asarray(roll_angles), size=n)
        R = R @ Rotation.from_rotvec(roll[:, None] * np.array([1.0, 0, 0])).as_matrix()
        depth = rng.uniform(0.0, gripper.max_opening_m / 2, size=n)
        seed_world = volume.index_to_world(seed_idx.astype(np.float64))
        t = seed_world + approach * depth[:, None]
        T = _keep_valid(poses_from(R, t), workspace, gripper)
        out.append(T)
        have += len(T)
    return np.concatenate(out)[:count] if out else np.zeros((0, 4, 4))
