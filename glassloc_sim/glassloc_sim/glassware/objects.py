"""The paper's five test objects, the table and the tray as parametric solids with masses and pybullet shapes.

Object frame: z up along the object's axis, origin on the axis at the resting plane (the lowest point of the
object in its upright pose is at z = 0), metres. Dimensions are typical of household glassware; the paper gives
none, so they are chosen to match its photographs (documented in docs/simulator.md).

Collision shapes are convex pieces that follow the render mesh: for solids of revolution each piece is the hull of
one quad of the wall strip swept over one angular sector, so cups stay hollow for pybullet as well; for the spoon,
the hull of a quarter of the cross-section between two stations. pybullet loads an OBJ with one ``o`` group per
convex piece as a compound of convex hulls.
"""

from __future__ import annotations

import itertools
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glassloc_ros.fileio import atomic_write
from glassloc_ros.geometry import tray_parts
from glassloc_sim.glassware.meshes import MeshError, box, mass_properties, revolve, sweep_sections

GLASS_DENSITY = 2500.0  # kg/m^3 soda-lime glass
PLASTIC_DENSITY = 1050.0  # kg/m^3 polystyrene (clear plastic spoon)
GLASS_IOR = 1.5
PLASTIC_IOR = 1.59

OBJECT_NAMES = ("wine_cup", "short_cup", "tall_cup", "toothbrush_holder", "spoon")


class UnknownObjectError(ValueError):
    """The object name is not one of :data:`OBJECT_NAMES`."""


@dataclass
class GlassObject:
    """A transparent test object: render mesh, material, mass properties and convex collision pieces.

    Attributes
    ----------
    name : str
    vertices : (V, 3) float64, metres, object frame.
    faces : (F, 3) int64, outward-oriented, watertight.
    ior : float, index of refraction of the material.
    density : float, kg/m^3.
    mass : float, kg; com : (3,) centre of mass; inertia : (3, 3) about the centre of mass (kg m^2).
    collision_pieces : list of (n, 3) float64 point sets whose convex hulls approximate the solid.
    radius : float, radius (m) of the footprint circle about the z axis (for clutter spacing).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    ior: float
    density: float
    collision_pieces: list[np.ndarray]
    material: str = "glass"
    mass: float = field(init=False)
    com: np.ndarray = field(init=False)
    inertia: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.mass, self.com, self.inertia = mass_properties(self.vertices, self.faces, self.density)

    @property
    def radius(self) -> float:
        return float(np.max(np.linalg.norm(self.vertices[:, :2], axis=1)))

    @property
    def height(self) -> float:
        return float(self.vertices[:, 2].max() - self.vertices[:, 2].min())

    def write_obj(self, path: str | os.PathLike) -> Path:
        """Write the render mesh as Wavefront OBJ (metres)."""
        return _write_obj(Path(path), [(self.name, self.vertices, self.faces)])

    def write_collision_obj(self, path: str | os.PathLike) -> Path:
        """Write the convex pieces as an OBJ with one ``o`` group per piece (hull triangles)."""
        from scipy.spatial import ConvexHull

        parts = []
        for k, pts in enumerate(self.collision_pieces):
            hull = ConvexHull(pts)
            parts.append((f"piece_{k}", pts, _orient_hull(pts, hull.simplices)))
        return _write_obj(Path(path), parts)

    def write_urdf(self, directory: str | os.PathLike) -> Path:
        """Write ``<name>.urdf`` with visual and collision OBJ files, mass and inertia into ``directory``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.write_obj(d / f"{self.name}.obj")
        self.write_collision_obj(d / f"{self.name}_collision.obj")
        inr = self.inertia
        urdf = f"""<?xml version="1.0"?>
<robot name="{self.name}">
  <link name="base_link">
    <contact><lateral_friction value="0.6"/><rolling_friction value="0.0001"/>
      <spinning_friction value="0.0001"/></contact>
    <inertial>
      <origin xyz="{self.com[0]:.6g} {self.com[1]:.6g} {self.com[2]:.6g}" rpy="0 0 0"/>
      <mass value="{self.mass:.6g}"/>
      <inertia ixx="{inr[0, 0]:.6g}" ixy="{inr[0, 1]:.6g}" ixz="{inr[0, 2]:.6g}"
               iyy="{inr[1, 1]:.6g}" iyz="{inr[1, 2]:.6g}" izz="{inr[2, 2]:.6g}"/>
    </inertial>
    <visual><geometry><mesh filename="{self.name}.obj"/></geometry>
      <material name="glass"><color rgba="0.8 0.9 1.0 0.3"/></material></visual>
    <collision><geometry><mesh filename="{self.name}_collision.obj"/></geometry></collision>
  </link>
</robot>
"""
        path = d / f"{self.name}.urdf"
        path.write_text(urdf)
        return path

    def load_into_pybullet(
        self,
        client: int,
        position: np.ndarray = (0.0, 0.0, 0.0),
        quaternion_xyzw: np.ndarray = (0.0, 0.0, 0.0, 1.0),
        *,
        cache_dir: str | os.PathLike | None = None,
    ) -> int:
        """Create this object as a dynamic pybullet body (compound of convex hulls); returns the body id."""
        import pybullet as p

        d = Path(cache_dir) if cache_dir is not None else _default_cache_dir()
        urdf = d / f"{self.name}.urdf"
        if not urdf.exists():
            self.write_urdf(d)
        return p.loadURDF(
            str(urdf), basePosition=list(position), baseOrientation=list(quaternion_xyzw), physicsClientId=client
        )


def _default_cache_dir() -> Path:
    root = os.environ.get("GLASSLOC_CACHE") or os.path.join(tempfile.gettempdir(), f"glassloc-{os.getuid()}")
    d = Path(root) / "glassware"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _orient_hull(pts: np.ndarray, simplices: np.ndarray) -> np.ndarray:
    c = pts.mean(0)
    t = pts[simplices]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    flip = np.einsum("ij,ij->i", n, t[:, 0] - c) < 0
    s = simplices.copy()
    s[flip] = s[flip][:, ::-1]
    return s


def _write_obj(path: Path, parts: list[tuple[str, np.ndarray, np.ndarray]]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    base = 1
    for name, v, f in parts:
        lines.append(f"o {name}")
        lines.extend(f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in v)
        lines.extend(f"f {a + base} {b + base} {c + base}" for a, b, c in f)
        base += len(v)
    return atomic_write(path, ("\n".join(lines) + "\n").encode())


# ----------------------------------------------------------------------------------------------------------------
# Solids of revolution from a wall strip: pairs (outer point, inner point) in (r, z).


def _strip_profile(outer: np.ndarray, inner: np.ndarray, rim_points: int = 6) -> np.ndarray:
    """Closed revolve profile: outer chain up, a rounded rim, inner chain down; axis points in between dropped."""
    o_top, i_top = outer[-1], inner[-1]
    mid = 0.5 * (o_top + i_top)
    half = 0.5 * np.linalg.norm(o_top - i_top)
    ang = np.linspace(0.0, np.pi, rim_points + 2)[1:-1]
    rim = np.stack([mid[0] + half * np.cos(ang), mid[1] + half * np.sin(ang)], -1)
    loop = np.vstack([outer, rim, inner[::-1]])
    on_axis = loop[:, 0] <= 1e-12
    keep = ~on_axis
    keep[0] = keep[-1] = True
    loop = loop[keep]
    loop[0, 0] = loop[-1, 0] = 0.0
    step = np.linalg.norm(np.diff(loop, axis=0), axis=1)
    return np.vstack([loop[:-1][step > 1e-7], loop[-1]])


def _strip_pieces(outer: np.ndarray, inner: np.ndarray, *, sectors: int = 12, max_quads: int = 10) -> list[np.ndarray]:
    """Convex pieces: each strip quad (outer_i, outer_i+1, inner_i+1, inner_i) swept over one sector."""
    n = len(outer)
    idx = np.unique(np.round(np.linspace(0, n - 1, min(n, max_quads + 1))).astype(int))
    ang = np.linspace(0.0, 2 * np.pi, sectors + 1)
    pieces = []
    for a0, a1 in itertools.pairwise(ang):
        for i0, i1 in itertools.pairwise(idx):
            rz = np.vstack([outer[i0 : i1 + 1], inner[i0 : i1 + 1]])
            # Sweep with the outer radius slightly enlarged so the polygonal hull does not cut inside the wall.
            scale = 1.0 / np.cos(0.5 * (a1 - a0))
            pts = [[r * scale * np.cos(a), r * scale * np.sin(a), z] for a in (a0, a1) for r, z in rz]
            pts += [[r * np.cos(a), r * np.sin(a), z] for a in (a0, a1) for r, z in rz]
            pts = np.unique(np.round(np.array(pts), 9), axis=0)
            pieces.append(pts)
    return pieces


def _offset_inward(curve: np.ndarray, wall: float) -> np.ndarray:
    """Offset an (r, z) curve (traversed upwards along the outside) by ``wall`` towards the inside."""
    d = np.gradient(curve, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    inward = np.stack([-d[:, 1], d[:, 0]], -1)  # rotate tangent +90 deg: points to the left = inside
    return curve + wall * inward


def _tumbler(r_bottom: float, r_top: float, height: float, wall: float, base: float, n: int = 48):
    """Straight or tapered tumbler: flat base of thickness ``base``, walls of thickness ``wall`` (metres)."""
    fillet = min(2.0 * wall, 0.004)
    z = np.linspace(fillet, height, n)
    r = r_bottom + (r_top - r_bottom) * z / height
    # Rounded bottom edge: quarter circle from (r_bottom - fillet, 0) to (r_bottom, fillet).
    q = np.linspace(-0.5 * np.pi, 0.0, 6)[:-1]
    corner = np.stack([r_bottom - fillet + fillet * np.cos(q), fillet + fillet * np.sin(q)], -1)
    side = np.stack([r, z], -1)
    outer = np.vstack([[0.0, 0.0], corner, side])
    slope = (r_top - r_bottom) / height
    wall_r = wall * np.sqrt(1 + slope**2)
    zi = np.clip(outer[:, 1], base, None)
    ri = np.interp(zi, z, r) - wall_r
    inner = np.stack([ri, zi], -1)
    inner[0] = [0.0, base]
    # Bottom quads: inner points of the corner lie on the inner floor.
    inner[1 : len(corner) + 1, 0] = np.linspace(0.3, 1.0, len(corner)) * (r_bottom - wall_r - fillet * 0.0)
    inner[1 : len(corner) + 1, 0] = np.minimum(inner[1 : len(corner) + 1, 0], ri[len(corner)])
    return outer, inner


def _wine_cup(n: int = 40):
    """Stemmed wine glass: foot r 35 mm, stem r 3.5 mm, bowl r 42 mm, 185 mm tall, 1.5 mm walls.

    Returns the render outer chain, render inner chain and the collision strips.
    """
    wall = 0.0015
    foot_r, foot_t, stem_r, stem_top = 0.035, 0.003, 0.0035, 0.085
    zc, bowl_r, bowl_h = 0.145, 0.042, 0.055  # bowl: quarter ellipse below zc, then tapering to the rim
    rim_r, top = 0.037, 0.185
    foot_o = np.array([[0.0, 0.0], [foot_r - 0.001, 0.0], [foot_r, 0.001], [foot_r - 0.002, foot_t]])
    zs = np.linspace(0.008, stem_top, 8)
    stem_o = np.stack([stem_r + 0.008 * np.exp(-(zs - 0.004) / 0.004), zs], -1)
    th = np.linspace(0.0, 0.5 * np.pi, n)
    bowl = np.stack([bowl_r * np.sin(th), zc - bowl_h * np.cos(th)], -1)
    zt = np.linspace(zc, top, 12)[1:]
    upper = np.stack([bowl_r + (rim_r - bowl_r) * ((zt - zc) / (top - zc)) ** 1.5, zt], -1)
    curve = np.vstack([bowl, upper])
    curve_in = _offset_inward(curve, wall)
    curve_in[0] = [0.0, curve[0, 1] + wall]
    curve_in[:, 0] = np.maximum(curve_in[:, 0], 0.0)
    first = int(np.argmax(curve_in[:, 0] > 1e-4))
    inner = np.vstack([[0.0, curve_in[0, 1]], curve_in[first:]])
    start = int(np.searchsorted(curve[:, 0], stem_r * 1.8))  # the bowl takes over from the stem here
    outer = np.vstack([foot_o, stem_o, curve[start:]])
    xs = np.linspace(0.0, foot_r - 0.001, 4)
    strips = [
        (np.stack([xs, np.zeros(4)], -1), np.stack([xs, np.full(4, foot_t)], -1)),  # foot disc
        (
            np.vstack([[foot_r - 0.002, foot_t], stem_o, curve[start]]),
            np.stack([np.zeros(10), np.r_[foot_t, zs, curve_in[0, 1]]], -1),
        ),
        (curve[start:], np.vstack([[0.0, curve_in[0, 1]], curve_in[start + 1 :]])),
    ]
    return outer, inner, strips


def _revolved(name: str, outer: np.ndarray, inner: np.ndarray, strips, *, segments: int, ior: float, density: float):
    profile = _strip_profile(outer, inner)
    v, f = revolve(profile, segments=segments)
    pieces = [pc for o, i in strips for pc in _strip_pieces(o, i, max_quads=max(2, 10 // len(strips) + 2))]
    return GlassObject(name, v, f, ior, density, pieces)


def _spoon(stations: int = 72, ring: int = 32) -> GlassObject:
    """Clear plastic spoon, 170 mm long, bowl 62 x 40 mm and 7 mm deep, 2.5 mm thick, lying along +x.

    A swept cross-section: an ellipse of width w(x) and thickness t, sheared vertically by the bowl's
    depth function, which keeps every section a simple closed curve (so the sweep is watertight).
    """
    t = 0.0025
    xc, a, wb, depth = 0.046, 0.031, 0.040, 0.007
    x = np.linspace(-0.092, xc + a, stations)
    u = np.clip((x - xc) / a, -1.0, 1.0)
    w_bowl = wb * np.sqrt(np.clip(1.0 - u**2, 0.0, None))
    neck = 0.006 + (0.013 - 0.006) * np.clip((0.0 - x) / 0.09, 0.0, 1.0) ** 0.7  # handle widens to its end
    w = np.where(x < xc - a, neck, np.maximum(w_bowl, np.where(x < xc, 0.006, 0.0)))
    w = np.maximum(w, 0.0025)
    rise = 0.010 * np.clip((xc - a - x) / 0.12, 0.0, None) ** 2  # handle curves up
    phi = np.linspace(0.0, 2 * np.pi, ring, endpoint=False)
    secs = []
    for xi, wi, ui, ri in zip(x, w, u, rise, strict=True):
        y = 0.5 * wi * np.cos(phi)
        shear = depth * np.minimum(1.0, (np.cos(phi) * wi / wb) ** 2 + ui**2) + ri
        z = 0.5 * t * np.sin(phi) + shear
        secs.append(np.stack([np.full(ring, xi), y, z], -1))
    secs = np.array(secs)
    secs[..., 2] -= secs[..., 2].min()
    v, f = sweep_sections(secs)
    # Convex pieces: quarter sections (by y) between coarse stations.
    idx = np.unique(np.round(np.linspace(0, stations - 1, 15)).astype(int))
    bins = np.digitize(np.cos(phi), [-0.5, 0.0, 0.5])
    pieces = []
    for i0, i1 in itertools.pairwise(idx):
        for b in range(4):
            sel = bins == b
            ext = sel | np.roll(sel, 1) | np.roll(sel, -1)  # overlap neighbours so pieces touch
            pieces.append(secs[i0 : i1 + 1][:, ext].reshape(-1, 3))
    obj = GlassObject("spoon", v, f, PLASTIC_IOR, PLASTIC_DENSITY, pieces, material="plastic")
    return obj


def make_object(name: str, *, segments: int = 64) -> GlassObject:
    """Build one of the paper's five test objects by name (see :data:`OBJECT_NAMES`).

    ``segments`` sets the angular tessellation of solids of revolution (render accuracy vs mesh size).
    """
    if name == "wine_cup":
        o, i, strips = _wine_cup()
        return _revolved(name, o, i, strips, segments=segments, ior=GLASS_IOR, density=GLASS_DENSITY)
    if name == "short_cup":  # strongly tapered (the paper: 'sharply tilted' surface)
        o, i = _tumbler(0.027, 0.042, 0.085, 0.0018, 0.005)
        return _revolved(name, o, i, [(o, i)], segments=segments, ior=GLASS_IOR, density=GLASS_DENSITY)
    if name == "tall_cup":
        o, i = _tumbler(0.030, 0.036, 0.150, 0.002, 0.008)
        return _revolved(name, o, i, [(o, i)], segments=segments, ior=GLASS_IOR, density=GLASS_DENSITY)
    if name == "toothbrush_holder":  # straight cylinder, thick walls: near-parallel contact planes
        o, i = _tumbler(0.034, 0.034, 0.110, 0.003, 0.010)
        return _revolved(name, o, i, [(o, i)], segments=segments, ior=GLASS_IOR, density=GLASS_DENSITY)
    if name == "spoon":
        return _spoon()
    raise UnknownObjectError(f"unknown object {name!r}; known: {', '.join(OBJECT_NAMES)}")


@dataclass
class Table:
    """Table: a box whose top surface is at z = 0 of the table frame, centred on the origin (metres)."""

    size_xy: tuple[float, float] = (1.2, 0.8)
    height: float = 0.73
    top_thickness: float = 0.03

    def mesh_top(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(4, 3) vertices, (2, 3) faces and (4, 2) uv of the textured top surface (z = 0)."""
        sx, sy = self.size_xy
        v = np.array([[-sx / 2, -sy / 2, 0], [sx / 2, -sy / 2, 0], [sx / 2, sy / 2, 0], [-sx / 2, sy / 2, 0]], float)
        return v, np.array([[0, 1, 2], [0, 2, 3]]), np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)

    def mesh_body(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed box under the top surface (the slab, opaque), kept 0.1 mm below z = 0 to avoid coplanarity."""
        sx, sy = self.size_xy
        return box([sx, sy, self.top_thickness], [0, 0, -self.top_thickness / 2 - 1e-4])


@dataclass
class Tray:
    """Open tray (base + four rim walls) for placing picked objects; frame at the base's bottom centre."""

    size: tuple[float, float, float] = (0.35, 0.25, 0.04)
    wall: float = 0.006

    def boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(size (3,), centre (3,)) of the five boxes (:func:`glassloc_ros.geometry.tray_parts`)."""
        return tray_parts(self.size, self.wall)

    def meshes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return [box(s, c) for s, c in self.boxes()]


def table_texture(resolution: int = 1024, *, seed: int = 0, kind: str = "wood") -> np.ndarray:
    """Procedural tabletop albedo (resolution, resolution, 3) float32 in [0.05, 0.8], deterministic per seed.

    ``kind``: ``"wood"`` (grain bands with multi-scale noise) or ``"noise"`` (band-limited random texture,
    rich in detail at every scale, good for correspondence). Both carry texture down to a few texels so that
    sub-pixel parallax is measurable.
    """
    if resolution < 8:
        raise ValueError(f"texture resolution must be >= 8, got {resolution}")
    if kind not in ("wood", "noise"):
        raise ValueError(f"texture kind must be 'wood' or 'noise', got {kind!r}")
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    n = resolution
    field_ = np.zeros((n, n))
    for sigma, amp in ((n / 32, 1.0), (n / 128, 0.6), (n / 512, 0.45), (0.7, 0.3)):
        f = gaussian_filter(rng.standard_normal((n, n)), sigma=max(sigma, 0.5), mode="wrap")
        field_ += amp * f / (f.std() + 1e-12)
    field_ /= field_.std()
    if kind == "wood":
        yy = np.arange(n)[:, None] / n
        grain = np.sin(2 * np.pi * (18 * yy + 0.35 * field_)) * 0.5 + 0.5
        lum = 0.25 + 0.35 * grain + 0.08 * np.tanh(field_)
        rgb = np.stack([lum * 1.0, lum * 0.72, lum * 0.45], -1)
    else:
        lum = 0.4 + 0.2 * np.tanh(field_)
        tint = gaussian_filter(rng.standard_normal((n, n, 3)), sigma=(n / 64, n / 64, 0), mode="wrap")
        rgb = lum[..., None] * (1 + 0.25 * np.tanh(tint))
    return np.clip(rgb, 0.05, 0.8).astype(np.float32)


__all__ = [
    "GLASS_IOR",
    "OBJECT_NAMES",
    "GlassObject",
    "MeshError",
    "Table",
    "Tray",
    "UnknownObjectError",
    "make_object",
    "table_texture",
]
