"""Geometric labels, workspace sampling and table collisions on analytic cups; gripper numbers match the arm."""

import numpy as np
import pytest

from glassloc_ros.grasp import GraspInputError, GripperGeometry, Workspace
from glassloc_ros.grasp.gripper import table_collision
from glassloc_ros.grasp.labels import GraspLabel, LabelConfig, label_grasps
from glassloc_ros.grasp.sampling import poses_from, sample_seeded, sample_uniform
from glassloc_ros.grasp.synthetic import Cup, make_scene


def side_grasp(centre, approach, closing):
    x = np.asarray(approach, float)
    z = np.asarray(closing, float)
    return poses_from(np.stack([x, np.cross(z, x), z], axis=1)[None], np.asarray(centre, float)[None])


@pytest.fixture
def cup_surface():
    rng = np.random.default_rng(1234)
    cup = Cup((0.0, 0.0), 0.025, 0.10)
    return cup, *cup.surface(0.0, spacing_m=0.002, rng=rng)


def test_labels_of_analytic_grasps(cup_surface):
    cup, pts, nrm = cup_surface
    cfg = LabelConfig(table_height_m=0.0)
    cases = {
        # straddle the cup at mid height from the side, closing across it: antipodal on the outer wall
        GraspLabel.SUCCESS: side_grasp([0, 0, 0.06], [1, 0, 0], [0, 1, 0]),
        # centre pushed 5 cm short of the cup: the closing region is empty
        GraspLabel.NO_OBJECT: side_grasp([-0.09, 0, 0.06], [1, 0, 0], [0, 1, 0]),
        # pushed through the cup: the palm hits the wall
        GraspLabel.COLLISION: side_grasp([0.045, 0, 0.06], [1, 0, 0], [0, 1, 0]),
        # top-down at the rim closing tangentially: the pads meet the wall edge-on, not antipodal
        GraspLabel.NOT_ANTIPODAL: side_grasp([0.025, 0, 0.10], [0, 0, -1], [0, 1, 0]),
        # side grasp 1 cm above the table: fingers below the table plane
        GraspLabel.TABLE_COLLISION: side_grasp([0, 0, 0.01], [1, 0, 0], [0, 1, 0]),
    }
    T = np.concatenate(list(cases.values()))
    labels, widths = label_grasps(T, pts, nrm, config=cfg)
    assert [GraspLabel(v) for v in labels] == list(cases)
    assert widths[0] == pytest.approx(2 * cup.radius_m, abs=0.003)


def test_table_collision_of_approach_directions():
    g = GripperGeometry()
    down = side_grasp([0, 0, 0.05], [0, 0, -1], [0, 1, 0])  # fingertips at 2 cm above the table
    up = side_grasp([0, 0, 0.05], [0, 0, 1], [0, 1, 0])  # palm below the table
    assert table_collision(np.concatenate([down, up]), g, table_height_m=0.0).tolist() == [False, True]


def test_samplers_respect_workspace_and_table():
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=2, voxel_size_m=0.005)
    ws = Workspace((-0.1, -0.1, 0.0), (0.1, 0.05, 0.12), table_height_m=0.0)
    g = GripperGeometry()
    for T in (sample_uniform(200, ws, rng=rng), sample_seeded(200, scene.volume, ws, rng=rng)):
        assert len(T) == 200
        assert ws.contains(T[:, :3, 3]).all()
        assert not table_collision(T, g, table_height_m=0.0, margin_m=ws.table_margin_m - 1e-9).any()
    # Seeded grasps find more successes than uniform ones on the same scene.
    cfg = LabelConfig(table_height_m=0.0)
    wide = Workspace.around(scene.volume, table_height_m=0.0)
    lab_s, _ = label_grasps(sample_seeded(400, scene.volume, wide, rng=rng), scene.points, scene.normals, config=cfg)
    lab_u, _ = label_grasps(sample_uniform(400, wide, rng=rng), scene.points, scene.normals, config=cfg)
    assert np.sum(lab_s == GraspLabel.SUCCESS) > np.sum(lab_u == GraspLabel.SUCCESS)


def test_workspace_rejects_bad_boxes():
    with pytest.raises(GraspInputError, match="min < max"):
        Workspace((0, 0, 0), (1, -1, 1))
    with pytest.raises(GraspInputError, match="max_approach_elevation_rad"):
        Workspace((0, 0, 0), (1, 1, 1), max_approach_elevation_rad=2.0)


def test_approach_elevation_bound():
    """Approach (grasp x) within the bound of the horizontal plane; both samplers honour it."""
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=2, voxel_size_m=0.005)
    bound = np.radians(20)
    ws = Workspace.around(scene.volume, table_height_m=0.0, max_approach_elevation_rad=bound)
    tilt = np.radians([0.0, 19.0, 21.0, 90.0])  # approach pitched down by these angles
    R = np.stack([[[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]] for a in tilt])
    T = poses_from(R, np.tile(np.array([0.0, 0.0, 0.08]), (4, 1)))
    assert Workspace.around(scene.volume).valid(T, GripperGeometry()).all()
    np.testing.assert_array_equal(ws.valid(T, GripperGeometry()), [True, True, False, False])
    for S in (sample_uniform(100, ws, rng=rng), sample_seeded(100, scene.volume, ws, rng=rng)):
        assert len(S) == 100 and np.all(np.abs(S[:, 2, 0]) <= np.sin(bound) + 1e-9)


def test_approach_clearance_keeps_the_pregrasp_above_the_table():
    """A grasp approached from below clears the table itself but not 10 cm back along its approach."""
    g = GripperGeometry()
    s45 = np.sqrt(0.5)
    T = np.concatenate(
        [
            side_grasp([0, 0, 0.12], [s45, 0, s45], [0, 1, 0]),  # approach rising 45 deg: from below the table
            side_grasp([0, 0, 0.12], [0, 0, -1], [0, 1, 0]),  # top-down: the pre-grasp is higher still
            side_grasp([0, 0, 0.05], [1, 0, 0], [0, 1, 0]),  # horizontal: the pre-grasp is as high
            side_grasp([0, 0, 0.12], [s45, 0, -s45], [0, 1, 0]),  # descending 45 deg
        ]
    )
    box = ((-0.3, -0.3, 0.0), (0.3, 0.3, 0.3))
    np.testing.assert_array_equal(Workspace(*box, table_height_m=0.0).valid(T, g), [True, True, True, True])
    ws = Workspace(*box, table_height_m=0.0, approach_clearance_m=0.10)
    np.testing.assert_array_equal(ws.valid(T, g), [False, True, True, True])
    # The same pose moved back by hand collides, so the check is the table test of that pose.
    back = T[:1].copy()
    back[:, :3, 3] -= 0.10 * back[:, :3, 0]
    assert table_collision(back, g, table_height_m=0.0, margin_m=ws.table_margin_m).all()
    # Without a table there is nothing to clear; samplers draw only clear grasps.
    assert Workspace(*box, approach_clearance_m=0.10).valid(T, g).all()
    rng = np.random.default_rng(1234)
    S = sample_uniform(200, ws, rng=rng)
    S_back = S.copy()
    S_back[:, :3, 3] -= 0.10 * S[:, :3, 0]
    assert len(S) == 200 and not table_collision(S_back, g, table_height_m=0.0, margin_m=0.005 - 1e-9).any()
    with pytest.raises(GraspInputError, match="approach_clearance_m"):
        Workspace(*box, approach_clearance_m=-0.1)


def test_gripper_defaults_match_the_arm_description():
    description = pytest.importorskip("glassloc_ros.arm.description")
    g = GripperGeometry()
    assert g.max_opening_m == pytest.approx(2 * description.FINGER_MAX_M)
    assert g.finger_thickness_m == pytest.approx(description.FINGER_PAD_THICKNESS_M)


def test_seeded_sampler_works_on_low_valued_dlvs():
    """Builder DLVs peak at a few hundredths: the seed threshold follows the volume's maximum."""
    from glassloc_ros.grasp import LikelihoodVolume

    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=1, voxel_size_m=0.005)
    v = scene.volume
    low = LikelihoodVolume(v.data * 0.04, v.T_world_grid, v.voxel_size_m)
    ws = Workspace.around(v, table_height_m=0.0)
    T = sample_seeded(50, low, ws, rng=rng)
    assert len(T) == 50
    cup = scene.cups[0]
    # seeds lie on the cup wall, so centres are within the push depth (<= 5 cm) plus the radius of the axis
    assert np.median(np.hypot(T[:, 0, 3] - cup.centre_xy[0], T[:, 1, 3] - cup.centre_xy[1])) < 0.06
    assert len(sample_seeded(5, LikelihoodVolume(np.zeros((4, 4, 4)), np.eye(4), 0.01), ws, rng=rng)) == 0
