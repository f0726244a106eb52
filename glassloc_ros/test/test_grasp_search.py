"""Particle search (Algorithm 1): convergence to an analytically known high-score set, determinism, NMS."""

import numpy as np
from scipy.spatial.transform import Rotation

from glassloc_ros.grasp import SearchConfig, SearchStatus, Workspace, particle_search
from glassloc_ros.grasp.sampling import sample_uniform
from glassloc_ros.grasp.search import diffuse, grasp_distance, non_maximum_suppression, systematic_resample
from glassloc_ros.grasp.synthetic import make_scene, side_grasp_score


def _setup():
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=1, voxel_size_m=0.005)
    cup = scene.cups[0]
    centre = np.array([*cup.centre_xy, cup.height_m / 2])
    ws = Workspace.around(scene.volume, table_height_m=scene.table_height_m)
    return scene, centre, ws, rng


def test_search_converges_to_the_analytic_optimum():
    _scene, centre, ws, rng = _setup()
    init = sample_uniform(100, ws, rng=rng)
    start = side_grasp_score(init, centre)
    res = particle_search(lambda T: side_grasp_score(T, centre), init, ws, config=SearchConfig(iterations=60), rng=rng)
    assert res.status is SearchStatus.OK
    assert start.max() < 0.5  # the uniform start is far from the optimum
    assert res.scores[0] > 0.85
    best = res.poses[0]
    assert np.linalg.norm(best[:3, 3] - centre) < 0.01
    assert abs(best[2, 0]) < 0.3 and abs(best[2, 2]) < 0.3  # approach and closing perpendicular to the axis
    # The final particle cloud concentrated near the optimum too (not only the single best).
    d = np.linalg.norm(res.final_particles[:, :3, 3] - centre, axis=1)
    assert np.median(d) < 0.03
    assert res.max_score_history[-1] > 0.5 and res.evaluations == 61 * 100


def test_search_is_deterministic_given_the_seed():
    _scene, centre, ws, _ = _setup()
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(7)
        init = sample_uniform(50, ws, rng=rng)
        runs.append(
            particle_search(
                lambda T: side_grasp_score(T, centre),
                init,
                ws,
                config=SearchConfig(particles=50, iterations=10, min_score=0.0),
                rng=rng,
            )
        )
    np.testing.assert_array_equal(runs[0].poses, runs[1].poses)
    np.testing.assert_array_equal(runs[0].scores, runs[1].scores)


def test_no_candidates_and_no_grasp_are_statuses():
    _, _centre, ws, rng = _setup()
    empty = particle_search(lambda T: np.ones(len(T)), np.zeros((0, 4, 4)), ws, rng=rng)
    assert empty.status is SearchStatus.NO_CANDIDATES
    init = sample_uniform(20, ws, rng=rng)
    none = particle_search(
        lambda T: np.zeros(len(T)), init, ws, config=SearchConfig(particles=20, iterations=3), rng=rng
    )
    assert none.status is SearchStatus.NO_GRASP and "no grasp scored" in none.reason


def test_diffusion_has_the_requested_covariance():
    rng = np.random.default_rng(1234)
    T = np.tile(np.eye(4), (20000, 1, 1))
    out = diffuse(T, 1e-4, 0.03, rng)
    np.testing.assert_allclose(np.var(out[:, :3, 3], axis=0), 1e-4, rtol=0.05)
    rv = Rotation.from_matrix(out[:, :3, :3]).as_rotvec()
    np.testing.assert_allclose(np.var(rv, axis=0), 0.03, rtol=0.06)


def test_resampling_follows_weights():
    rng = np.random.default_rng(1234)
    idx = systematic_resample(np.array([0.0, 1.0, 3.0, 0.0]), rng)
    assert set(idx.tolist()) <= {1, 2} and np.sum(idx == 2) == 3


def test_nms_treats_a_half_turn_about_the_approach_as_the_same_grasp():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, :3, :3] = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()  # same parallel-jaw grasp
    T[2, :3, 3] = [0.05, 0, 0]
    dt, ang = grasp_distance(T[0], T)
    np.testing.assert_allclose(ang, 0, atol=1e-7)
    np.testing.assert_allclose(dt, [0, 0, 0.05], atol=1e-12)
    keep = non_maximum_suppression(T, np.array([0.9, 0.8, 0.7]), translation_m=0.02, angle_rad=0.5, max_keep=10)
    assert keep.tolist() == [0, 2]
