"""Glass columns: transparent objects, upright or lying flat, located in a glass-cue volume without a model of them.

A volume whose voxels are high where every viewpoint's ray sees glass (the "no depth fits" cue, ``fusion:
nofit``) is a soft visual hull: an upright object standing on the table shows as a column of high voxels
above its footprint, while a ray that crosses glass in one view only (a streak behind the object) stays near
the middle of the range. The finder counts, for every table cell, the share of voxels between ``z_min_m`` and
``z_max_m`` above the table whose cue reaches ``glass_level`` (a footprint map), averages that share over a disc
of ``radius_m`` (a matched filter for a cup's footprint), and takes the peaks greedily, each at least
``separation_m`` from the ones before, while the disc's share is at least ``min_support``. Each peak's centre is
refined by mean shift to the share-weighted centroid of the footprint within ``refine_radius_m``. A second pass
takes the same peaks of the share at glass level in ``bowl_band_m`` (a wine glass's bowl, at least
``bowl_min_support``; above 1 turns it off) away from the columns found, for a glass whose thin foot the
footprint misses, refined on that share. A third pass (``min_coverage`` below 1) takes an object at the edge
of what the viewpoints see together: voxels the builder marks unseen (0, ``cue_min_views``) count as unknown,
not as free, so the disc's share is taken over its seen cells where at least ``min_coverage`` of it is seen,
and the column's walls over its seen voxels; its centre leans towards the seen part, and it is never called flat
(a footprint the edge cuts is no shape to judge). A column's height
is the top of the cue column above it (the highest slice where ``top_share`` of the disc is at glass level),
and a column that reaches ``upright_height_m`` is an upright object. Lower ones are flat objects (the spoon) or
the ghosts where rays through different objects cross.

A flat object's cue also rises above it (the two viewpoints' rays through a 17 cm spoon cross well above the
table), so height alone calls about half the spoons upright. A column is ``flat`` when it lacks the walls an
upright object shows (the disc's share at glass level below ``wall_shares`` in the 2-4 and 4-6 cm bands, and
no wine-glass bowl: below ``bowl_share`` in ``bowl_band_m``) and its footprint (the cells at ``shape_level``
connected to its centre, within ``shape_radius_m``) is long and narrow (the share-weighted second moments: at
most ``flat_max_width_m`` across, elongation at least ``flat_min_elongation``), or, walls or not, narrower than
any upright glass's footprint (at most ``narrow_width_m``) and ``narrow_elongation`` times as long as wide (a
spoon left alone on the table: its rays' hull then shows walls). Flat columns get one top-down
grasp across the footprint's long axis and come after the upright ones; columns that are neither get no
grasps.

This is a simplified, named model (upright objects on a horizontal table, seen from viewpoints whose rays
cross); ``glassloc_sim``'s column study measures it against the simulator's true object positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from glassloc_ros.grasp.errors import GraspInputError
from glassloc_ros.grasp.volume import LikelihoodVolume


@dataclass(frozen=True)
class ColumnConfig:
    """Parameters of :func:`find_columns` (metres above the table; shares in [0, 1])."""

    glass_level: float = 0.8
    z_min_m: float = 0.0
    z_max_m: float = 0.02
    radius_m: float = 0.024
    refine_radius_m: float = 0.04
    min_support: float = 0.9
    separation_m: float = 0.07
    max_columns: int = 8
    top_share: float = 0.2
    upright_height_m: float = 0.06
    blur_m: float = 0.01
    wall_bands_m: tuple[tuple[float, float], ...] = ((0.02, 0.04), (0.04, 0.06))
    wall_shares: tuple[float, ...] = (0.7, 0.4)
    bowl_band_m: tuple[float, float] = (0.08, 0.16)
    bowl_share: float = 0.5
    bowl_min_support: float = 0.9
    shape_radius_m: float = 0.10
    shape_level: float = 0.7
    flat_max_width_m: float = 0.08
    flat_min_elongation: float = 1.5
    narrow_width_m: float = 0.05
    narrow_elongation: float = 3.0
    min_coverage: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 < self.glass_level < 1.0:
            raise GraspInputError(f"glass_level must be in (0, 1), got {self.glass_level}")
        if not (np.isfinite(self.z_min_m) and np.isfinite(self.z_max_m) and self.z_min_m < self.z_max_m):
            raise GraspInputError(f"need z_min_m < z_max_m, got {self.z_min_m}, {self.z_max_m}")
        for key in ("radius_m", "refine_radius_m", "separation_m"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise GraspInputError(f"{key} must be positive, got {value}")
        if not (self.bowl_min_support > 0.0 and np.isfinite(self.bowl_min_support)):
            raise GraspInputError(f"bowl_min_support must be positive (above 1: off), got {self.bowl_min_support}")
        if not (0.0 < self.min_support <= 1.0 and 0.0 < self.top_share <= 1.0):
            raise GraspInputError("min_support and top_share must be in (0, 1]")
        if self.max_columns < 1:
            raise GraspInputError(f"max_columns must be >= 1, got {self.max_columns}")
        if len(self.wall_bands_m) != len(self.wall_shares):
            raise GraspInputError("wall_bands_m and wall_shares need one share per band")
        for lo, hi in (*self.wall_bands_m, self.bowl_band_m):
            if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
                raise GraspInputError(f"a band needs 0 <= low < high, got ({lo}, {hi})")
        if not 0.0 < self.min_coverage <= 1.0:
            raise GraspInputError(f"min_coverage must be in (0, 1], got {self.min_coverage}")
        if not (self.shape_radius_m > 0 and self.flat_max_width_m > 0 and self.flat_min_elongation >= 1.0):
            raise GraspInputError("need shape_radius_m > 0, flat_max_width_m > 0 and flat_min_elongation >= 1")


@dataclass(frozen=True)
class GlassColumn:
    """One upright object as the finder sees it (world frame)."""

    xy: tuple[float, float]  # centre of the footprint (metres)
    support: float  # share of the disc's column voxels at glass level (the peak's height)
    height_m: float  # top of the cue column above the table
    radius_m: float  # radius of a disc of the footprint's area, less the cue's blur
    upright: bool = True  # the cue column reaches ``upright_height_m``: an upright object (else flat, or a ghost)
    open_top: bool = False  # the column reaches the volume's top: the object may be taller
    flat: bool = False  # no walls, a long narrow footprint: an object lying on the table (never also upright)
    axis_rad: float = 0.0  # heading of the footprint's long axis (world, radians)
    length_m: float = 0.0  # the footprint's extent along (4 sigma) and across its long axis, less the blur
    width_m: float = 0.0
    centroid_xy: tuple[float, float] = (0.0, 0.0)  # the footprint's share-weighted centre within shape_radius_m

    def bounding_cylinder(
        self,
        table_height_m: float,
        *,
        min_radius_m: float = 0.035,
        max_radius_m: float = 0.045,
        margin_m: float = 0.005,
        top_m: float = 0.02,
        open_top_m: float = 0.06,
    ) -> tuple[np.ndarray, float, float]:
        """(centre (3,) world, radius, height) of an upright cylinder the arm must not enter: the footprint's
        radius (clipped to ``min_radius_m``..``max_radius_m``: a glass widens towards its rim, which the footprint
        does not show) plus ``margin_m``, from the table to ``top_m`` above the column's top (a rim the cue's
        column stops short of), ``open_top_m`` when the column leaves the volume (a wine glass is 19 cm tall)."""
        radius = float(np.clip(self.radius_m, min_radius_m, max_radius_m)) + margin_m
        height = float(self.height_m) + (open_top_m if self.open_top else top_m)
        return np.array([self.xy[0], self.xy[1], table_height_m + height / 2]), radius, height


def _horizontal_grid(volume: LikelihoodVolume) -> None:
    R = volume.T_world_grid[:3, :3]
    if not np.allclose(R, np.eye(3), atol=1e-6):
        raise GraspInputError("the column finder needs a grid whose axes are the world axes (z up)")


def _disc(radius_vox: float) -> np.ndarray:
    r = max(1, int(np.ceil(radius_vox)))
    y, x = np.mgrid[-r : r + 1, -r : r + 1]
    return (x * x + y * y <= radius_vox * radius_vox).astype(np.float64)


def footprint_map(volume: LikelihoodVolume, table_height_m: float, config: ColumnConfig) -> np.ndarray:
    """(X, Y) share of the voxels between ``z_min_m`` and ``z_max_m`` above the table at glass level."""
    return _footprint(volume, table_height_m, config)[0]


def _footprint(volume: LikelihoodVolume, table_height_m: float, config: ColumnConfig) -> tuple[np.ndarray, ...]:
    """(share, seen share, share among the seen voxels) of each (X, Y) cell's voxels between ``z_min_m`` and
    ``z_max_m`` above the table; a voxel is seen when its value is above 0 (the builder's mark of a voxel too
    few viewpoints see, ``cue_min_views``)."""
    _horizontal_grid(volume)
    z = volume.T_world_grid[2, 3] + volume.voxel_size_m * np.arange(volume.shape[2]) - table_height_m
    sel = (z >= config.z_min_m) & (z <= config.z_max_m)
    if not np.any(sel):
        raise GraspInputError(
            f"the volume holds no slice {config.z_min_m}-{config.z_max_m} m above the table at {table_height_m} m"
        )
    band = volume.data[:, :, sel]
    share = (band >= config.glass_level).mean(axis=2)
    seen = (band > 0).mean(axis=2)
    return share, seen, np.divide(share, seen, out=np.zeros_like(share), where=seen > 0)


def _disc_mean(values: np.ndarray, disc: np.ndarray) -> np.ndarray:
    """``values`` averaged over ``disc`` around each cell (outside the map counts as 0)."""
    return ndimage.convolve(values, disc / disc.sum(), mode="constant", cval=0.0)


def _seen_support(support: np.ndarray, seen: np.ndarray, disc: np.ndarray, min_coverage: float) -> np.ndarray:
    """A disc-averaged share (``support``, :func:`_disc_mean`) taken over the disc's seen cells only (``seen``:
    each cell's seen share), where the disc is at least ``min_coverage`` seen; 0 elsewhere."""
    cover = _disc_mean(seen, disc)
    return np.where(cover >= min_coverage, support / np.maximum(cover, 1e-9), 0.0)


def find_columns(
    volume: LikelihoodVolume, *, table_height_m: float = 0.0, config: ColumnConfig | None = None
) -> list[GlassColumn]:
    """The glass columns of ``volume``, strongest first (see the module docstring)."""
    config = config or ColumnConfig()
    share, seen, seen_share = _footprint(volume, table_height_m, config)
    vs = volume.voxel_size_m
    disc = _disc(config.radius_m / vs)
    ix, iy = np.meshgrid(np.arange(share.shape[0]), np.arange(share.shape[1]), indexing="ij")
    z = volume.T_world_grid[2, 3] + vs * np.arange(volume.shape[2]) - table_height_m
    high = volume.data >= config.glass_level
    every = (share, high, None)  # unseen voxels count as no glass
    support = _disc_mean(share, disc)
    passes = [(share, support, config.min_support, every)]
    in_bowl = (z >= config.bowl_band_m[0]) & (z < config.bowl_band_m[1])
    if config.bowl_min_support <= 1.0 and np.any(in_bowl):  # then glasses whose foot the footprint misses
        bowl = high[:, :, in_bowl].mean(axis=2)
        passes.append((bowl, _disc_mean(bowl, disc), config.bowl_min_support, every))
    if config.min_coverage < 1.0:  # then objects at the edge of what the viewpoints see, on their seen voxels
        edge = _seen_support(support, seen, disc, config.min_coverage)
        passes.append((seen_share, edge, config.min_support, (seen_share, high, volume.data > 0)))
    out: list[GlassColumn] = []
    for refine_map, s, threshold, voxels in passes:
        s = s.copy()
        for c in out:  # a bowl or an edge above a column already found is that column
            ij = (np.asarray(c.xy) - volume.T_world_grid[:2, 3]) / vs
            s[(ix - ij[0]) ** 2 + (iy - ij[1]) ** 2 <= (config.separation_m / vs) ** 2] = 0.0
        _peaks(volume, (ix, iy), refine_map, s, threshold, voxels, z, config, out)
    return sorted(out, key=lambda c: (not c.upright, not c.flat))  # stable: upright, flat, others; each by support


def _peaks(volume, grid, refine_map, s, threshold, maps, z, config: ColumnConfig, out: list[GlassColumn]) -> None:
    """Greedy peaks of ``s`` (a disc-averaged share map) down to ``threshold``, refined on ``refine_map``;
    appends each new column to ``out``. ``grid``: the (X, Y) cell index arrays; ``maps``: the footprint share,
    the volume's voxels at glass level and its seen voxels (None: every voxel counts as seen)."""
    vs = volume.voxel_size_m
    ix, iy = grid
    share, high, seen = maps
    while len(out) < config.max_columns:
        i, j = np.unravel_index(int(np.argmax(s)), s.shape)
        peak = float(s[i, j])
        if peak < threshold:
            break
        ci, cj = float(i), float(j)
        for _ in range(20):  # mean shift: the share-weighted centroid within the refine radius, until it stays
            near = (ix - ci) ** 2 + (iy - cj) ** 2 <= (config.refine_radius_m / vs) ** 2
            w = refine_map * near
            if w.sum() <= 0:
                break
            ni, nj = float((w * ix).sum() / w.sum()), float((w * iy).sum() / w.sum())
            moved = np.hypot(ni - ci, nj - cj)
            ci, cj = ni, nj
            if moved < 0.1:
                break
        s[(ix - i) ** 2 + (iy - j) ** 2 <= (config.separation_m / vs) ** 2] = 0.0
        s[(ix - ci) ** 2 + (iy - cj) ** 2 <= (config.separation_m / vs) ** 2] = 0.0
        xy = volume.index_to_world(np.array([ci, cj, 0.0]))[:2]
        if any(np.hypot(*(xy - np.asarray(c.xy))) < config.separation_m for c in out):
            continue  # the mean shift ran onto a column already found (a footprint wider than the separation)
        near = (ix - ci) ** 2 + (iy - cj) ** 2 <= (config.radius_m / vs) ** 2
        if seen is None:
            column_share = high[near].mean(axis=0)  # (Z,) share of the disc at glass level per slice
        else:  # among the disc's seen voxels per slice
            n_seen = seen[near].sum(axis=0)
            column_share = np.divide(high[near].sum(axis=0), n_seen, out=np.zeros(len(z)), where=n_seen > 0)
        up = np.flatnonzero((column_share >= config.top_share) & (z >= config.z_min_m))
        height = float(z[up].max() + vs / 2) if len(up) else float(config.z_max_m)
        area = float((share * ((ix - ci) ** 2 + (iy - cj) ** 2 <= (config.separation_m / vs) ** 2) >= 0.5).sum())
        radius = max(float(np.sqrt(area / np.pi) * vs) - config.blur_m, vs)
        open_top = bool(len(up)) and up.max() == len(z) - 1
        shape = _footprint_shape(volume, share, (ci, cj), config)
        walls = all(
            _band(column_share, z, b) >= t for b, t in zip(config.wall_bands_m, config.wall_shares, strict=True)
        )
        bowl = _band(column_share, z, config.bowl_band_m) >= config.bowl_share
        # A footprint the edge of the seen region cuts is no shape to judge (half a cup is long and narrow).
        whole = seen is None or bool(np.all(seen[near][:, (z >= config.z_min_m) & (z <= config.z_max_m)]))
        flat = (
            whole
            and not bowl
            and (
                (
                    not walls
                    and shape["width"] <= config.flat_max_width_m
                    and shape["elongation"] >= config.flat_min_elongation
                )
                or (shape["width"] <= config.narrow_width_m and shape["elongation"] >= config.narrow_elongation)
            )
        )
        upright = height >= config.upright_height_m and not flat
        out.append(
            GlassColumn(
                (float(xy[0]), float(xy[1])),
                peak,
                height,
                radius,
                upright,
                open_top,
                flat,
                shape["axis"],
                max(shape["length"] - config.blur_m, vs),
                max(shape["width"] - config.blur_m, vs),
                shape["centroid"],
            )
        )


def _band(column_share: np.ndarray, z: np.ndarray, band: tuple[float, float]) -> float:
    """Mean of a column's per-slice share over the slices in ``band`` (metres above the table); 0 if none."""
    sel = (z >= band[0]) & (z < band[1])
    return float(column_share[sel].mean()) if np.any(sel) else 0.0


def _footprint_shape(volume: LikelihoodVolume, share: np.ndarray, centre_ij, config: ColumnConfig) -> dict:
    """Second moments of a column's footprint: the cells at ``shape_level`` or more connected to its centre
    (a neighbour's footprint that touches it stays apart at that level), within ``shape_radius_m``; long-axis
    heading (world), 4-sigma length and width, elongation (sigma ratio), share-weighted centre."""
    vs = volume.voxel_size_m
    r = int(np.ceil(config.shape_radius_m / vs))
    i0, j0 = (round(c) for c in centre_ij)
    lo_i, lo_j = max(0, i0 - r), max(0, j0 - r)
    win = share[lo_i : i0 + r + 1, lo_j : j0 + r + 1]
    ii, jj = np.mgrid[lo_i : lo_i + win.shape[0], lo_j : lo_j + win.shape[1]]
    inside = ((ii - centre_ij[0]) ** 2 + (jj - centre_ij[1]) ** 2) * vs * vs <= config.shape_radius_m**2
    labels, _ = ndimage.label((win >= config.shape_level) & inside)
    near = labels[max(0, i0 - lo_i - 2) : i0 - lo_i + 3, max(0, j0 - lo_j - 2) : j0 - lo_j + 3]
    xy = volume.index_to_world(np.array([centre_ij[0], centre_ij[1], 0.0]))[:2]
    none = {"axis": 0.0, "length": 0.0, "width": 0.0, "elongation": 1.0, "centroid": (float(xy[0]), float(xy[1]))}
    if not np.any(near > 0):
        return none
    sel = labels == np.bincount(near[near > 0]).argmax()  # the component at the centre (most cells near it)
    if np.count_nonzero(sel) < 4:
        return none
    w = win[sel]
    pts = np.stack([ii[sel], jj[sel]], axis=1).astype(np.float64) * vs
    ev, evec = np.linalg.eigh(np.cov(pts.T, aweights=w))
    ev = np.maximum(ev, 1e-12)
    mean_ij = (pts * w[:, None]).sum(axis=0) / w.sum() / vs
    c = volume.index_to_world(np.array([mean_ij[0], mean_ij[1], 0.0]))[:2]
    return {
        "axis": float(np.arctan2(evec[1, 1], evec[0, 1])),
        "length": float(4.0 * np.sqrt(ev[1])),
        "width": float(4.0 * np.sqrt(ev[0])),
        "elongation": float(np.sqrt(ev[1] / ev[0])),
        "centroid": (float(c[0]), float(c[1])),
    }


@dataclass(frozen=True)
class ColumnGraspConfig:
    """Side grasps of a glass column, shaped as the simulator's ground-truth grasp of an upright object.

    The approach comes from the robot's side (the heading from ``approach_origin_xy`` to the column), pitched
    ``pitch_deg`` down, with the fingers closing horizontally, opened ``opening_margin_m`` wider than the column.
    The pad centre is ``height_m`` above the table (lower for a column shorter than ``height_m + top_margin_m``)
    and set back from the column's axis towards the robot so that the palm (``palm_setback_m`` behind the pad
    centre) clears a wall ``setback_radius_m`` from the axis by ``palm_clearance_m`` (a glass widens towards its
    rim, which the footprint does not show: the widest of the test glassware is 4.2 cm). Each column gives one
    grasp per turn in ``turns_deg`` about its axis (a cup is the same from every side; a turned approach often
    reaches where the straight one puts the elbow into the table).

    A flat column gets one grasp from above (the simulator's ground-truth grasp of the spoon): the fingers close
    across the footprint's long axis at the column's centre (the widest part, where the disc's share peaks),
    the pad tips ``flat_tip_clearance_m`` above the table, opened the footprint's width plus
    ``opening_margin_m`` (at least ``flat_min_opening_m``).
    """

    height_m: float = 0.06
    min_height_m: float = 0.03
    top_margin_m: float = 0.015
    pitch_deg: float = 15.0
    palm_setback_m: float = 0.03
    palm_clearance_m: float = 0.01
    min_radius_m: float = 0.025
    max_radius_m: float = 0.045
    setback_radius_m: float = 0.04
    opening_margin_m: float = 0.025
    turns_deg: tuple[float, ...] = (0.0, 20.0, -20.0, 40.0, -40.0, 60.0, -60.0)
    flat_tip_clearance_m: float = 0.002
    flat_min_opening_m: float = 0.06

    def __post_init__(self) -> None:
        if not (0 < self.min_height_m <= self.height_m and 0 < self.min_radius_m <= self.max_radius_m
                and self.setback_radius_m > 0):  # fmt: skip
            raise GraspInputError("need 0 < min_height_m <= height_m and 0 < min_radius_m <= max_radius_m")
        if not self.turns_deg:
            raise GraspInputError("turns_deg must name at least one turn")


def column_grasps(
    columns: list[GlassColumn],
    *,
    approach_origin_xy: tuple[float, float],
    table_height_m: float = 0.0,
    gripper_opening_m: float = 0.10,
    config: ColumnGraspConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame grasps (N, 4, 4), their columns' index (N,) and the finger openings (N,) of the upright and
    flat columns, column by column in the order given and, per upright column, turn by turn in
    ``config.turns_deg``'s order. An upright column's opening is its diameter (its radius clipped to
    ``min_radius_m``..``max_radius_m``) plus ``opening_margin_m``, at most ``gripper_opening_m``."""
    config = config or ColumnGraspConfig()
    origin = np.asarray(approach_origin_xy, dtype=np.float64)
    pitch = np.radians(config.pitch_deg)
    poses, owner, widths = [], [], []
    for i, col in enumerate(columns):
        if col.flat:
            poses.append(flat_grasp(col, table_height_m, config))
            owner.append(i)
            width = max(config.flat_min_opening_m, col.width_m + config.opening_margin_m)
            widths.append(min(float(gripper_opening_m), width))
            continue
        if not col.upright:
            continue
        centre = np.asarray(col.xy, dtype=np.float64)
        radius = float(np.clip(col.radius_m, config.min_radius_m, config.max_radius_m))
        width = min(float(gripper_opening_m), 2 * radius + config.opening_margin_m)
        setback = max(0.0, config.setback_radius_m + config.palm_clearance_m - config.palm_setback_m)
        height = max(config.min_height_m, min(config.height_m, col.height_m - config.top_margin_m))
        base_heading = np.arctan2(*(centre - origin)[::-1])
        for turn in config.turns_deg:
            h = base_heading + np.radians(turn)
            horiz = np.array([np.cos(h), np.sin(h), 0.0])
            T = np.eye(4)
            T[:3, 0] = np.cos(pitch) * horiz + np.array([0.0, 0.0, -np.sin(pitch)])
            T[:3, 2] = np.cross([0.0, 0.0, 1.0], horiz)
            T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
            T[:3, 3] = np.array([*centre, table_height_m + height]) - setback * horiz
            poses.append(T)
            owner.append(i)
            widths.append(width)
    if not poses:
        return np.zeros((0, 4, 4)), np.zeros(0, dtype=np.int64), np.zeros(0)
    return np.array(poses), np.array(owner, dtype=np.int64), np.array(widths)


def inside_margin(xy, box_min_xy, box_max_xy, margin_m: float) -> np.ndarray:
    """(N,) whether each point of ``xy`` (N, 2) lies at least ``margin_m`` inside the box's sides (world xy)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    lo, hi = np.asarray(box_min_xy, dtype=np.float64)[:2], np.asarray(box_max_xy, dtype=np.float64)[:2]
    return np.all((xy - lo >= margin_m) & (hi - xy >= margin_m), axis=1)


def flat_grasp(col: GlassColumn, table_height_m: float, config: ColumnGraspConfig) -> np.ndarray:
    """(4, 4) world grasp of a flat column from above: approach straight down (x), fingers closing (z) across
    the footprint's long axis, the grasp point ``palm_setback_m`` + ``flat_tip_clearance_m`` above the table."""
    a = float(col.axis_rad)
    T = np.eye(4)
    T[:3, 0] = [0.0, 0.0, -1.0]
    T[:3, 2] = [-np.sin(a), np.cos(a), 0.0]
    T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
    T[:3, 3] = [col.xy[0], col.xy[1], table_height_m + config.palm_setback_m + config.flat_tip_clearance_m]
    return T


def flat_boxes(
    columns: list[GlassColumn], table_height_m: float, *, height_m: float = 0.02, margin_m: float = 0.01
) -> list[tuple[np.ndarray, float, tuple[float, float, float]]]:
    """(centre (3,) world, heading rad, size (x, y, z)) of a box around each flat column's footprint: its length
    and width plus ``margin_m``, ``height_m`` tall from the table (lower than an executor's flat-object limit, so
    a grasp on it is planned as on a flat object: held from above, released tilted if needed). Along its long
    axis the box stops short of the upright columns' :func:`obstacle_cylinders` (a spoon's handle reaches
    under a glass's rim; shapes that overlapped would block every lift of either), keeping the side that holds
    the flat column's centre."""
    cylinders = obstacle_cylinders(columns, table_height_m)
    out = []
    for col in columns:
        if not col.flat:
            continue
        axis = np.array([np.cos(col.axis_rad), np.sin(col.axis_rad)])
        across = np.array([-axis[1], axis[0]])
        origin = np.asarray(col.centroid_xy, dtype=np.float64)
        half_l, half_w = (col.length_m + margin_m) / 2, (col.width_m + margin_m) / 2
        lo, hi = -half_l, half_l
        grip = float((np.asarray(col.xy) - origin) @ axis)  # the flat column's centre, along the axis
        for centre, radius, _ in cylinders:
            d = centre[:2] - origin
            if abs(d @ across) >= half_w + radius:
                continue
            u0, u1 = d @ axis - radius, d @ axis + radius
            if u1 <= grip:
                lo = max(lo, u1)
            elif u0 >= grip:
                hi = min(hi, u0)
        mid = (lo + hi) / 2 if hi > lo else grip
        length = max(hi - lo, margin_m)
        centre = np.array([*(origin + mid * axis), table_height_m + height_m / 2])
        out.append((centre, float(col.axis_rad), (float(length), col.width_m + margin_m, height_m)))
    return out


def obstacle_cylinders(
    columns: list[GlassColumn], table_height_m: float, *, min_radius_m: float = 0.015
) -> list[tuple[np.ndarray, float, float]]:
    """The upright columns' :meth:`GlassColumn.bounding_cylinder`, each radius at most 45 % of the distance to the
    nearest other upright column (two glasses cannot overlap; cylinders that touched would block every lift of
    the one held), but at least ``min_radius_m``."""
    up = [c for c in columns if c.upright]
    out = []
    for k, col in enumerate(up):
        centre, radius, height = col.bounding_cylinder(table_height_m)
        gaps = [np.hypot(*(np.subtract(col.xy, o.xy))) for i, o in enumerate(up) if i != k]
        if gaps:
            radius = max(min_radius_m, min(radius, 0.45 * min(gaps)))
        out.append((centre, radius, height))
    return out
