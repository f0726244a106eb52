"""Watertight triangle meshes from parametric profiles, and their mass properties (ROS-free).

Glass is rendered as a dielectric, which needs closed, outward-oriented surfaces: every mesh here is built so
that each edge is shared by exactly two triangles and the signed volume is positive.
"""

from __future__ import annotations

import numpy as np


class MeshError(ValueError):
    """A profile or mesh is malformed (self-intersecting profile, open surface, wrong shapes)."""


def revolve(profile: np.ndarray, *, segments: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Revolve a closed (r, z) profile about the z axis into a watertight mesh.

    Parameters
    ----------
    profile : (N, 2) float
        Points (r, z) in metres of a simple closed loop in the half plane r >= 0 whose first and last points lie on
        the axis (r == 0); interior points must have r > 0. The loop is closed through the axis.
    segments : int
        Number of angular steps.

    Returns
    -------
    vertices : (V, 3) float64, faces : (F, 3) int64, outward-oriented.
    """
    p = np.asarray(profile, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise MeshError(f"profile must be (N >= 3, 2), got {p.shape}")
    if abs(p[0, 0]) > 1e-12 or abs(p[-1, 0]) > 1e-12:
        raise MeshError("profile must start and end on the axis (r == 0)")
    inner = p[1:-1]
    if np.any(inner[:, 0] <= 0):
        raise MeshError("interior profile points must have r > 0")
    if segments < 3:
        raise MeshError("segments must be >= 3")
    m = len(inner)
    ang = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.stack(
        [
            inner[None, :, 0] * np.cos(ang)[:, None],
            inner[None, :, 0] * np.sin(ang)[:, None],
            np.broadcast_to(inner[:, 1], (segments, m)),
        ],
        axis=-1,
    ).reshape(-1, 3)  # index a * m + i
    bottom = len(ring)
    top = bottom + 1
    verts = np.vstack([ring, [[0.0, 0.0, p[0, 1]], [0.0, 0.0, p[-1, 1]]]])
    a = np.arange(segments)[:, None]
    a1 = (a + 1) % segments
    i = np.arange(m - 1)[None, :]
    v00, v01, v10, v11 = a * m + i, a * m + i + 1, a1 * m + i, a1 * m + i + 1
    quads = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3), np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    aa = np.arange(segments)
    cap0 = np.stack([np.full(segments, bottom), (aa + 1) % segments * m, aa * m], -1)
    cap1 = np.stack([np.full(segments, top), aa * m + m - 1, (aa + 1) % segments * m + m - 1], -1)
    faces = np.concatenate([quads, cap0, cap1]).astype(np.int64)
    if signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def sweep_sections(sections: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Close a sequence of (S, K, 3) cross-section rings into a watertight tube with fan end caps.

    Ring k must be a simple closed loop; consecutive rings are joined point to point.
    """
    sec = np.asarray(sections, dtype=np.float64)
    if sec.ndim != 3 or sec.shape[2] != 3 or sec.shape[0] < 2 or sec.shape[1] < 3:
        raise MeshError(f"sections must be (S >= 2, K >= 3, 3), got {sec.shape}")
    S, K, _ = sec.shape
    verts = np.vstack([sec.reshape(-1, 3), sec[0].mean(0), sec[-1].mean(0)])
    c0, c1 = S * K, S * K + 1
    s = np.arange(S - 1)[:, None]
    k = np.arange(K)[None, :]
    k1 = (k + 1) % K
    v00, v01, v10, v11 = s * K + k, s * K + k1, (s + 1) * K + k, (s + 1) * K + k1
    quads = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3), np.stack([v00, v11, v01], -1).reshape(-1, 3)])
    kk = np.arange(K)
    cap0 = np.stack([np.full(K, c0), kk, (kk + 1) % K], -1)
    cap1 = np.stack([np.full(K, c1), (S - 1) * K + (kk + 1) % K, (S - 1) * K + kk], -1)
    faces = np.concatenate([quads, cap0, cap1]).astype(np.int64)
    if signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def box(size: np.ndarray, centre: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box mesh of full extents ``size`` (3,) metres around ``centre`` (3,)."""
    size = np.asarray(size, dtype=np.float64)
    centre = np.zeros(3) if centre is None else np.asarray(centre, dtype=np.float64)
    corners = np.array([[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)])
    verts = corners * size + centre
    faces = np.array(
        [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6],
         [1, 3, 5], [3, 7, 5]],
        dtype=np.int64,
    )  # fmt: skip
    return verts, faces


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume (m^3) enclosed by a closed mesh: positive when faces are oriented outwards."""
    t = vertices[faces]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def is_watertight(faces: np.ndarray) -> bool:
    """True when every undirected edge is used by exactly two faces with opposite directions."""
    f = np.asarray(faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed, counts = np.unique(e, axis=0, return_counts=True)
    if np.any(counts != 1):
        return False
    rev = {tuple(x) for x in directed[:, ::-1]}
    return all(tuple(x) in rev for x in directed)


def mass_properties(vertices: np.ndarray, faces: np.ndarray, density: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (3,) and inertia tensor about the centre of mass (3, 3) of a closed mesh.

    Uses the signed-tetrahedra decomposition (exact for a closed polyhedron of uniform density, kg/m^3).
    """
    t = vertices[faces]
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))  # 6 * tet volume
    vol = vol6.sum() / 6.0
    if vol <= 0:
        raise MeshError("mesh encloses no positive volume (open or inward-oriented)")
    com = (vol6[:, None] * (a + b + c)).sum(0) / (4.0 * vol6.sum())
    # Second moments of each tetrahedron (origin, a, b, c): integral of x_i x_j over the tet.
    s = a + b + c
    prod = np.einsum("ni,nj->nij", a, a) + np.einsum("ni,nj->nij", b, b) + np.einsum("ni,nj->nij", c, c)
    second = (vol6[:, None, None] / 120.0) * (prod + np.einsum("ni,nj->nij", s, s))
    C = second.sum(0) * density  # covariance-like integral rho * x x^T about the origin
    mass = vol * density
    C_com = C - mass * np.outer(com, com)
    inertia = np.trace(C_com) * np.eye(3) - C_com
    return float(mass), com, inertia
