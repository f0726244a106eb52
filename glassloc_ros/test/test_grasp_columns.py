"""Glass columns: the finder on synthetic glass-cue volumes, the grasps it shapes, the detector's columns method."""

from __future__ import annotations

import numpy as np
import pytest

from glassloc_ros.grasp import DetectionStatus, DetectorConfig, GraspDetector, GraspInputError, LikelihoodVolume
from glassloc_ros.grasp.columns import (
    ColumnConfig,
    ColumnGraspConfig,
    GlassColumn,
    column_grasps,
    find_columns,
    flat_boxes,
    obstacle_cylinders,
)
from glassloc_ros.grasp.gripper import GripperGeometry

VOXEL = 0.004
LO = np.array([-0.2, -0.16, -0.01])
SHAPE = (100, 80, 42)
BASE_XY = (0.0, -0.72)


def cue_volume(objects, *, seed=0, streaks=True) -> LikelihoodVolume:
    """A cue volume: background in [0, 0.75), upright cylinders (x, y, r, h) at 0.95, and streaks (rays through
    glass seen by one view only) at 0.6-0.75 that the finder must not take for objects."""
    rng = np.random.default_rng(seed)
    data = rng.uniform(0.0, 0.75, SHAPE).astype(np.float32)
    ix, iy, iz = np.meshgrid(*(np.arange(n) for n in SHAPE), indexing="ij")
    x, y, z = LO[0] + VOXEL * ix, LO[1] + VOXEL * iy, LO[2] + VOXEL * iz
    for cx, cy, r, h in objects:
        inside = ((x - cx) ** 2 + (y - cy) ** 2 <= r * r) & (z >= 0.0) & (z <= h)
        data[inside] = 0.95
        if streaks:  # the object's shadow in one view: a band behind it along +y
            band = (np.abs(x - cx) <= r) & (y > cy + r) & (y < cy + r + 0.08) & (z >= 0.0)
            data[band] = np.maximum(data[band], 0.7)
    T = np.eye(4)
    T[:3, 3] = LO
    return LikelihoodVolume(data, T, VOXEL)


def test_finds_each_upright_object_once_near_its_axis():
    objects = [(0.05, -0.02, 0.035, 0.12), (-0.09, 0.06, 0.04, 0.085)]
    cols = find_columns(cue_volume(objects), table_height_m=0.0)
    assert len(cols) == 2
    for cx, cy, _, _ in objects:
        d = min(np.hypot(c.xy[0] - cx, c.xy[1] - cy) for c in cols)
        assert d < 0.006
    for c in cols:
        assert c.support > 0.9
        assert 0.02 < c.radius_m < 0.05


def test_the_column_height_follows_the_object():
    cols = find_columns(cue_volume([(0.0, 0.0, 0.035, 0.10)]), table_height_m=0.0)
    assert len(cols) == 1 and cols[0].height_m == pytest.approx(0.10, abs=0.01)


def test_an_empty_table_has_no_column():
    assert find_columns(cue_volume([]), table_height_m=0.0) == []


def test_a_table_below_the_volume_is_refused():
    with pytest.raises(GraspInputError, match="no slice"):
        find_columns(cue_volume([]), table_height_m=0.5)


def test_a_tilted_grid_is_refused():
    v = cue_volume([])
    T = v.T_world_grid.copy()
    c, s = np.cos(0.3), np.sin(0.3)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    with pytest.raises(GraspInputError, match="world axes"):
        find_columns(LikelihoodVolume(v.data, T, VOXEL))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"glass_level": 1.0},
        {"z_min_m": 0.05, "z_max_m": 0.02},
        {"radius_m": 0.0},
        {"min_support": 0.0},
        {"bowl_min_support": 0.0},
        {"wall_shares": (0.7,)},
        {"flat_min_elongation": 0.5},
        {"min_coverage": 0.0},
        {"min_coverage": 1.5},
    ],
)
def test_bad_column_config_is_refused(kwargs):
    with pytest.raises(GraspInputError):
        ColumnConfig(**kwargs)


def test_grasps_come_from_the_robot_side_close_horizontally_and_turn_about_the_axis():
    col = GlassColumn((0.05, 0.0), 1.0, 0.12, 0.03)
    cfg = ColumnGraspConfig()
    T, owner, width = column_grasps([col], approach_origin_xy=BASE_XY, config=cfg)
    assert T.shape == (len(cfg.turns_deg), 4, 4) and np.all(owner == 0)
    assert np.all(width == pytest.approx(min(0.10, 2 * col.radius_m + cfg.opening_margin_m)))
    for G in T:
        R = G[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        assert abs(G[2, 2]) < 1e-9  # fingers close horizontally
        assert G[2, 0] == pytest.approx(-np.sin(np.radians(cfg.pitch_deg)))  # pitched down
        assert G[2, 3] == pytest.approx(cfg.height_m)
        # the approach points at the axis: the axis lies ahead of the pad centre, set back for the palm
        to_axis = np.array([*col.xy, G[2, 3]]) - G[:3, 3]
        ahead = to_axis @ G[:3, 0] / np.cos(np.radians(cfg.pitch_deg))
        assert ahead == pytest.approx(cfg.setback_radius_m + cfg.palm_clearance_m - cfg.palm_setback_m, abs=1e-6)
    straight = T[0, :2, 0] / np.linalg.norm(T[0, :2, 0])
    heading = np.subtract(col.xy, BASE_XY) / np.linalg.norm(np.subtract(col.xy, BASE_XY))
    assert straight == pytest.approx(heading)


def test_a_short_column_is_held_below_its_top():
    T, _, _ = column_grasps([GlassColumn((0.0, 0.0), 1.0, 0.05, 0.03)], approach_origin_xy=BASE_XY)
    assert np.all(T[:, 2, 3] == pytest.approx(0.05 - ColumnGraspConfig().top_margin_m))


def test_the_bounding_cylinder_covers_the_column():
    centre, radius, height = GlassColumn((0.1, 0.02), 1.0, 0.12, 0.01).bounding_cylinder(0.0)
    assert centre == pytest.approx([0.1, 0.02, height / 2]) and radius == pytest.approx(0.04)
    assert height == pytest.approx(0.14)
    _, _, height = GlassColumn((0.1, 0.02), 1.0, 0.16, 0.04, open_top=True).bounding_cylinder(0.0)
    assert height == pytest.approx(0.22)  # the column left the volume: the glass may be taller


def test_a_glass_whose_thin_foot_the_footprint_misses_is_found_by_its_bowl():
    """A wine glass whose foot shows faintly (one slice of the 0-2 cm band) and whose bowl (8-16 cm) shows fully:
    the second pass finds it as an upright column under the bowl; with that pass off it is lost."""
    v = cue_volume([(-0.09, -0.04, 0.035, 0.12)])
    ix, iy, iz = np.meshgrid(*(np.arange(n) for n in SHAPE), indexing="ij")
    x, y, z = LO[0] + VOXEL * ix - 0.06, LO[1] + VOXEL * iy - 0.03, LO[2] + VOXEL * iz
    data = v.data.copy()
    data[(x * x + y * y <= 0.04**2) & (z >= 0.08)] = 0.95  # the bowl
    data[(x * x + y * y <= 0.006**2) & (z >= 0.0) & (z < 0.08)] = 0.95  # the stem
    data[(x * x + y * y <= 0.035**2) & (z >= 0.0) & (z < 0.004)] = 0.95  # the foot, faint in the footprint
    vol = LikelihoodVolume(data, v.T_world_grid, VOXEL)
    cols = find_columns(vol, table_height_m=0.0)
    assert len(cols) == 2 and all(c.upright for c in cols)
    assert np.hypot(cols[1].xy[0] - 0.06, cols[1].xy[1] - 0.03) < 0.006 and cols[1].height_m > 0.12
    assert len(find_columns(vol, table_height_m=0.0, config=ColumnConfig(bowl_min_support=1.5))) == 1


def test_a_column_through_the_volume_top_is_open():
    cols = find_columns(cue_volume([(0.0, 0.0, 0.035, 0.5), (0.1, 0.05, 0.035, 0.1)]), table_height_m=0.0)
    assert [c.open_top for c in sorted(cols, key=lambda c: c.xy[0])] == [True, False]


def detector(**kw) -> GraspDetector:
    cfg = dict(method="columns", table_height_m=0.0, approach_origin_xy=BASE_XY, max_approach_azimuth_rad=1.0)
    cfg.update(kw)
    return GraspDetector(None, DetectorConfig(**cfg))


def test_the_columns_method_returns_grasps_on_the_objects_strongest_first():
    objects = [(0.05, -0.02, 0.035, 0.12), (-0.09, 0.06, 0.04, 0.085)]
    det = detector().detect(cue_volume(objects), max_grasps=20)
    assert det.status is DetectionStatus.OK and len(det.objects) == 2
    assert len(det.poses) <= 20 and np.all(np.diff(det.scores) <= 0)
    assert np.all((det.widths_m > 0.05) & (det.widths_m <= GripperGeometry().max_opening_m))
    for G in det.poses:  # every grasp's pads straddle one object's axis
        d = [np.hypot(*(G[:2, 3] - np.array([cx, cy]))) for cx, cy, _, _ in objects]
        assert min(d) < 0.03


def test_a_column_at_the_workspaces_side_is_an_obstacle_but_no_target_with_an_edge_margin():
    objects = [(0.05, -0.02, 0.035, 0.12), (-0.09, 0.125, 0.035, 0.12)]  # the second 3.1 cm from the box's far side
    vol = cue_volume(objects)

    def targets(det):
        return {int(np.argmin([np.hypot(*(G[:2, 3] - np.array(o[:2]))) for o in objects])) for G in det.poses}

    assert targets(detector().detect(vol, max_grasps=20)) == {0, 1}
    det = detector(column_edge_margin_m=0.04).detect(vol, max_grasps=20)
    assert det.status is DetectionStatus.OK and len(det.objects) == 2 and targets(det) == {0}
    with pytest.raises(GraspInputError, match="column_edge_margin_m"):
        detector(column_edge_margin_m=-0.01)


def test_the_columns_method_on_an_empty_table_says_so():
    det = detector().detect(cue_volume([]))
    assert det.status is DetectionStatus.NO_CANDIDATES and "no glass column" in det.reason


def test_the_columns_method_needs_the_base_and_the_table():
    with pytest.raises(GraspInputError, match="approach_origin_xy"):
        DetectorConfig(method="columns", table_height_m=0.0)
    with pytest.raises(GraspInputError, match="method"):
        DetectorConfig(method="vgn")
    with pytest.raises(GraspInputError, match="classifier"):
        GraspDetector(None, DetectorConfig())


def test_a_low_round_column_gets_no_grasp_and_comes_after_the_upright_ones():
    """A low footprint that is not long and narrow (a ghost where rays cross): not upright, not flat, no grasp."""
    objects = [(0.05, -0.02, 0.035, 0.12), (-0.09, 0.06, 0.04, 0.03)]
    cols = find_columns(cue_volume(objects), table_height_m=0.0)
    assert [(c.upright, c.flat) for c in cols] == [(True, False), (False, False)]
    assert np.hypot(cols[1].xy[0] + 0.09, cols[1].xy[1] - 0.06) < 0.006
    _, owner, _ = column_grasps(cols, approach_origin_xy=BASE_XY)
    assert set(owner.tolist()) == {0}


def spoon_volume(heading_deg: float, *, hull_top_m: float = 0.14, cup=True) -> LikelihoodVolume:
    """A spoon's cue, turned ``heading_deg``: its footprint (0-2 cm up, blurred as a cue volume shows it), a bowl
    7 x 5.4 cm centred at (0.05, 0.02) and a 2.4 cm handle 12 cm long, with the thin hull two viewpoints' rays
    make above the bowl (1.3 cm radius, up to ``hull_top_m``); and a cup."""
    v = cue_volume([(-0.09, -0.04, 0.035, 0.12)] if cup else [], streaks=False)
    ix, iy, iz = np.meshgrid(*(np.arange(n) for n in SHAPE), indexing="ij")
    x, y, z = LO[0] + VOXEL * ix - 0.05, LO[1] + VOXEL * iy - 0.02, LO[2] + VOXEL * iz
    a = np.radians(heading_deg)
    u, w = np.cos(a) * x + np.sin(a) * y, -np.sin(a) * x + np.cos(a) * y
    data = v.data.copy()
    foot = ((u / 0.035) ** 2 + (w / 0.027) ** 2 <= 1.0) | ((u < 0.0) & (u > -0.12) & (np.abs(w) < 0.012))
    data[foot & (z >= 0.0) & (z <= 0.02)] = 0.95
    data[(x * x + y * y <= 0.013**2) & (z >= 0.0) & (z <= hull_top_m)] = 0.95
    return LikelihoodVolume(data, v.T_world_grid, VOXEL)


@pytest.mark.parametrize("heading_deg", [0.0, 35.0, -70.0])
def test_a_long_narrow_wall_less_column_is_flat_however_tall_its_hull(heading_deg):
    """The spoon: a long, narrow footprint without walls is flat even where the rays' hull above it is taller
    than upright_height_m; its long axis, length and width follow the footprint."""
    cols = find_columns(spoon_volume(heading_deg), table_height_m=0.0)
    assert [(c.upright, c.flat) for c in cols] == [(True, False), (False, True)]
    spoon = cols[1]
    assert spoon.height_m > ColumnConfig().upright_height_m  # height alone would call it upright
    assert np.hypot(spoon.xy[0] - 0.05, spoon.xy[1] - 0.02) < 0.01
    off = (np.degrees(spoon.axis_rad) - heading_deg + 90.0) % 180.0 - 90.0
    assert abs(off) < 5.0
    assert 0.09 < spoon.length_m < 0.15 and 0.03 < spoon.width_m < 0.07


def test_a_footprint_narrower_than_any_glass_is_flat_even_with_walls():
    """A spoon alone on the table: its rays' hull rises like walls (2-6 cm) but its footprint is narrower than any
    upright glass's and over three times as long as wide: flat."""
    v = cue_volume([], streaks=False)
    ix, iy, iz = np.meshgrid(*(np.arange(n) for n in SHAPE), indexing="ij")
    x, y, z = LO[0] + VOXEL * ix - 0.05, LO[1] + VOXEL * iy - 0.02, LO[2] + VOXEL * iz
    data = v.data.copy()
    foot = ((x / 0.035) ** 2 + (y / 0.025) ** 2 <= 1.0) | ((x < 0.0) & (x > -0.12) & (np.abs(y) < 0.008))
    data[foot & (z >= 0.0) & (z <= 0.02)] = 0.95
    data[(x * x + y * y <= 0.024**2) & (z >= 0.0) & (z <= 0.07)] = 0.95  # the hull: walls, no bowl
    (col,) = find_columns(LikelihoodVolume(data, v.T_world_grid, VOXEL), table_height_m=0.0)
    assert col.flat and not col.upright
    wide = ColumnConfig(narrow_width_m=0.01)  # without the narrow-footprint rule its walls make it upright
    (col,) = find_columns(LikelihoodVolume(data, v.T_world_grid, VOXEL), table_height_m=0.0, config=wide)
    assert col.upright and not col.flat


def test_walls_make_a_column_upright_whatever_its_footprint():
    cols = find_columns(cue_volume([(0.0, 0.0, 0.035, 0.10)]), table_height_m=0.0)
    assert cols[0].upright and not cols[0].flat


def test_a_flat_column_is_held_from_above_across_its_long_axis():
    col = GlassColumn((0.05, 0.02), 1.0, 0.04, 0.02, upright=False, flat=True, axis_rad=np.radians(30.0),
                      length_m=0.12, width_m=0.04)  # fmt: skip
    cfg = ColumnGraspConfig()
    T, owner, width = column_grasps([col], approach_origin_xy=BASE_XY, config=cfg)
    assert T.shape == (1, 4, 4) and owner.tolist() == [0]
    G = T[0]
    assert np.allclose(G[:3, :3] @ G[:3, :3].T, np.eye(3), atol=1e-9) and np.linalg.det(G[:3, :3]) > 0
    assert G[:3, 0] == pytest.approx([0.0, 0.0, -1.0])  # straight down
    assert abs(G[:2, 2] @ [np.cos(np.radians(30.0)), np.sin(np.radians(30.0))]) < 1e-9  # closes across the axis
    assert G[:3, 3] == pytest.approx([0.05, 0.02, cfg.palm_setback_m + cfg.flat_tip_clearance_m])
    assert width[0] == pytest.approx(max(cfg.flat_min_opening_m, 0.04 + cfg.opening_margin_m))
    (centre, heading, size), = flat_boxes([col], 0.0)  # fmt: skip
    assert heading == pytest.approx(np.radians(30.0)) and size[2] < 0.03 and centre[2] == pytest.approx(size[2] / 2)


def test_a_flat_box_stops_short_of_an_upright_neighbour():
    """A spoon's handle under a glass's rim: the box keeps the side with the grasp and ends at the cylinder."""
    cup = GlassColumn((0.10, 0.0), 1.0, 0.12, 0.035)
    spoon = GlassColumn((0.0, 0.0), 1.0, 0.04, 0.02, upright=False, flat=True, axis_rad=0.0, length_m=0.16,
                        width_m=0.04, centroid_xy=(0.03, 0.0))  # fmt: skip
    (c_cup, r_cup, _), = obstacle_cylinders([cup, spoon], 0.0)  # fmt: skip
    (centre, _, size), = flat_boxes([cup, spoon], 0.0)  # fmt: skip
    assert centre[0] + size[0] / 2 == pytest.approx(c_cup[0] - r_cup)  # ends where the cup's cylinder starts
    assert centre[0] - size[0] / 2 == pytest.approx(0.03 - (0.16 + 0.01) / 2)  # the far end stays
    (centre, _, size), = flat_boxes([spoon], 0.0)  # fmt: skip
    assert centre[0] == pytest.approx(0.03) and size[0] == pytest.approx(0.17)


def test_the_columns_method_keeps_a_flat_grasp_after_the_upright_ones_within_max_grasps():
    """A flat object's grasp (from above, so outside the side grasps' approach limits) is always in the answer,
    after the upright columns' grasps, even when those alone would fill max_grasps."""
    det = detector(max_approach_elevation_rad=0.5).detect(spoon_volume(20.0), max_grasps=3)
    assert det.status is DetectionStatus.OK and len(det.poses) == 3
    assert [G[2, 0] for G in det.poses][-1] == pytest.approx(-1.0)  # the last one comes from above
    assert np.all(np.abs(det.poses[:2, 2, 0]) < 0.5)  # the others are the cup's side grasps


def test_obstacle_cylinders_of_neighbours_do_not_overlap():
    cols = [
        GlassColumn((0.0, 0.0), 1.0, 0.12, 0.04),
        GlassColumn((0.06, 0.0), 1.0, 0.12, 0.04),
        GlassColumn((0.0, 0.15), 1.0, 0.12, 0.04),
        GlassColumn((0.1, 0.1), 1.0, 0.03, 0.04, upright=False),
    ]
    cyl = obstacle_cylinders(cols, 0.0)
    assert len(cyl) == 3  # the flat one is no obstacle
    assert cyl[0][1] == pytest.approx(0.027) and cyl[1][1] == pytest.approx(0.027)  # 45 % of their 6 cm
    assert cyl[2][1] == pytest.approx(cols[2].bounding_cylinder(0.0)[1])  # far from both: its own radius


def test_a_cup_at_the_edge_of_what_both_viewpoints_see_is_found_on_its_seen_voxels():
    """A cup cut by the region the builder marks unseen (0: fewer than ``cue_min_views`` viewpoints see it), with
    40 % of its footprint left: the edge pass finds it, upright, near the seen part; with ``min_coverage`` 1 (the
    unseen voxels count as no glass) it is lost. A sliver (a quarter of the disc seen) stays unfound, and a
    volume without unseen voxels gives the same columns either way."""
    cx, cy, r = 0.10, 0.0, 0.035
    v = cue_volume([(cx, cy, r, 0.10), (-0.08, 0.02, 0.035, 0.12)])
    ix = np.arange(SHAPE[0])[:, None, None]
    x = LO[0] + VOXEL * ix

    def cut(x_edge):
        data = v.data.copy()
        data[np.broadcast_to(x > x_edge, SHAPE)] = 0.0
        return LikelihoodVolume(data, v.T_world_grid, VOXEL)

    edge = cut(cx - 0.2 * r)
    off = find_columns(edge, table_height_m=0.0, config=ColumnConfig(min_coverage=1.0))
    on = find_columns(edge, table_height_m=0.0)
    assert len(off) == 1 and len(on) == 2
    found = [c for c in on if c.xy[0] > 0.0]
    assert len(found) == 1 and found[0].upright and abs(found[0].xy[1] - cy) < 0.006 and cx - found[0].xy[0] < 0.03
    assert len(find_columns(cut(cx - 0.6 * r), table_height_m=0.0)) == 1
    full = (find_columns(v, table_height_m=0.0, config=ColumnConfig(min_coverage=c)) for c in (1.0, 0.5))
    assert [c.xy for c in next(full)] == [c.xy for c in next(full)]
