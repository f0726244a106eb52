"""Particle search (Algorithm 1): convergence to an analytically known high-score set, determinism, NMS; the
approach-azimuth constraint (grasps pointing away from the robot) in the workspace, the samplers and the search."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from glassloc_ros.grasp import (
    DetectorConfig,
    FeatureConfig,
    GraspClassifier,
    GraspDetector,
    GraspInputError,
    GripperGeometry,
    SearchConfig,
    SearchStatus,
    Workspace,
    particle_search,
)
from glassloc_ros.grasp.sampling import poses_from, sample_seeded, sample_uniform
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


# ---- approach azimuth constraint -------------------------------------------------------------------------------

ORIGIN = (0.0, -0.72)  # the demo's base_link xy in the scene frame: the robot looks along +y


def _approach(directions: list[tuple[float, float, float]], centre=(0.0, 0.0, 0.06)) -> np.ndarray:
    """Poses at ``centre`` whose approach axis (grasp x) is each direction (any closing axis)."""
    R = []
    for d in directions:
        x = np.asarray(d, dtype=np.float64) / np.linalg.norm(d)
        hint = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        z = np.cross(x, hint)
        z /= np.linalg.norm(z)
        R.append(np.stack([x, np.cross(z, x), z], axis=1))
    return poses_from(np.array(R), np.tile(centre, (len(R), 1)))


def _ws(**kwargs) -> Workspace:
    return Workspace((-0.1, -0.1, 0.0), (0.1, 0.1, 0.15), table_height_m=0.0, **kwargs)


def test_approach_azimuth_keeps_grasps_pointing_away_from_the_robot():
    ws = _ws(approach_origin_xy=ORIGIN, max_approach_azimuth_rad=np.radians(60))
    c, s = np.cos(np.radians(50)), np.sin(np.radians(50))
    T = _approach(
        [
            (0, 1, 0),  # away from the robot (the origin is at -y): passes
            (0, -1, 0),  # from the far side, pointing back at the robot: refused
            (s, c, 0),  # 50 deg off the outward heading: passes
            (1, 0, 0),  # 90 deg: refused
            (0, 1, -1),  # 45 deg down, heading away: passes (the bound is on the heading only)
            (0, -1, -1),  # 45 deg down, heading back: refused
            (0, 0, -1),  # top-down: no heading, passes
            (0, -0.05, -1),  # 3 deg off vertical, heading back: within the vertical tolerance, passes
            (0, -0.6, -1),  # 31 deg off vertical, heading back: refused
        ]
    )
    expect = [True, False, True, False, True, False, True, True, False]
    assert ws.approach_azimuth_ok(T).tolist() == expect
    assert ws.valid(T, GripperGeometry()).tolist() == expect
    # The heading is measured from the origin to each grasp's own centre: a grasp at the box's +x side
    # pointing along +x is outward there (this tests the direction, not a fixed axis).
    side = Workspace(
        (-1.0, -1.0, 0.0), (1.0, 1.0, 0.15), approach_origin_xy=(0.0, 0.0), max_approach_azimuth_rad=np.radians(30)
    )
    T_side = _approach([(1, 0, 0), (1, 0, 0)])
    T_side[:, :3, 3] = [[0.5, 0.0, 0.06], [0.0, 0.5, 0.06]]
    assert side.approach_azimuth_ok(T_side).tolist() == [True, False]


def test_approach_azimuth_off_changes_nothing_and_bad_values_are_refused():
    rng = np.random.default_rng(1234)
    T = sample_uniform(200, _ws(), rng=rng)
    off = _ws()
    assert off.approach_azimuth_ok(T).all() and off.valid(T, GripperGeometry()).all()
    # pi admits every heading
    assert _ws(approach_origin_xy=ORIGIN, max_approach_azimuth_rad=np.pi).valid(T, GripperGeometry()).all()
    for kwargs, words in (
        ({"approach_origin_xy": ORIGIN}, "both"),
        ({"max_approach_azimuth_rad": 1.0}, "both"),
        ({"approach_origin_xy": (0.0, 1.0, 2.0), "max_approach_azimuth_rad": 1.0}, "two finite"),
        ({"approach_origin_xy": (np.nan, 0.0), "max_approach_azimuth_rad": 1.0}, "two finite"),
        ({"approach_origin_xy": ORIGIN, "max_approach_azimuth_rad": 0.0}, "(0, pi]"),
        ({"approach_origin_xy": ORIGIN, "max_approach_azimuth_rad": 4.0}, "(0, pi]"),
        ({"approach_origin_xy": ORIGIN, "max_approach_azimuth_rad": np.nan}, "(0, pi]"),
        ({"vertical_tolerance_rad": -0.1}, "vertical_tolerance_rad"),
    ):
        with pytest.raises(GraspInputError, match=words.replace("(", r"\(").replace("]", r"\]")):
            _ws(**kwargs)
    with pytest.raises(GraspInputError, match="both"):
        DetectorConfig(max_approach_azimuth_rad=1.0)


def test_samplers_respect_the_approach_azimuth():
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=2, voxel_size_m=0.005)
    free = Workspace.around(scene.volume, table_height_m=0.0)
    bound = Workspace.around(
        scene.volume, table_height_m=0.0, approach_origin_xy=ORIGIN, max_approach_azimuth_rad=np.radians(45)
    )
    for sample, at_least in (
        (lambda ws: sample_uniform(80, ws, rng=rng), 80),
        # GPG-like seeds approach along surface normals: those on a cup's far wall point back at the robot, and
        # rejection in its 20 rounds may leave a few short (M <= count; the detector fills up with uniform ones).
        (lambda ws: sample_seeded(80, scene.volume, ws, rng=rng), 60),
    ):
        unconstrained = sample(free)
        assert not bound.approach_azimuth_ok(unconstrained).all()  # so the next check can fail
        T = sample(bound)
        assert at_least <= len(T) <= 80
        assert bound.approach_azimuth_ok(T).all() and bound.valid(T, GripperGeometry()).all()


def test_search_output_respects_the_approach_azimuth():
    """Diffusion steps out of the constraint are rejected, and no grasp outside it is returned (min_score 0)."""
    _scene, centre, free, rng = _setup()
    ws = Workspace.around(
        _scene.volume, table_height_m=0.0, approach_origin_xy=ORIGIN, max_approach_azimuth_rad=np.radians(45)
    )
    score = lambda T: side_grasp_score(T, centre)  # noqa: E731
    # Started inside, the cloud stays inside, although diffusion at sigma_r2 = 0.5 would take it out at once.
    init = sample_uniform(60, ws, rng=rng)
    cfg = SearchConfig(particles=60, iterations=15, min_score=0.0, max_grasps=60, nms_translation_m=0.0)
    stepped = diffuse(init, cfg.sigma_t2, 0.5, np.random.default_rng(5))
    assert not ws.approach_azimuth_ok(stepped).all()
    res = particle_search(score, init, ws, config=dataclasses.replace(cfg, sigma_r2=0.5), rng=rng)
    assert res.status is SearchStatus.OK and ws.approach_azimuth_ok(res.final_particles).all()
    assert ws.valid(res.poses, GripperGeometry()).all()
    # Started from unconstrained candidates (some pointing back, scored 0), none of those is returned.
    init = sample_uniform(60, free, rng=rng)
    assert not ws.approach_azimuth_ok(init).all()
    res = particle_search(score, init, ws, config=dataclasses.replace(cfg, iterations=0), rng=rng)
    assert 0 < len(res.poses) < 60 and ws.valid(res.poses, GripperGeometry()).all()
    # With the paper's diffusion the best grasp is still the analytic optimum's side grasp, from the robot's side.
    res = particle_search(score, sample_uniform(60, ws, rng=rng), ws, config=cfg, rng=rng)
    assert res.scores[0] > 0.8 and np.linalg.norm(res.poses[0][:3, 3] - centre) < 0.015
    assert ws.valid(res.poses, GripperGeometry()).all()
    # No valid particle at all: a status with a reason, not a grasp outside the workspace.
    away = Workspace.around(
        _scene.volume, table_height_m=0.0, approach_origin_xy=(0.0, 5.0), max_approach_azimuth_rad=0.01
    )
    T_back = _approach([(0, 1, 0)] * 4, centre=centre)  # heading to +y, the origin is beyond: refused
    none = particle_search(
        lambda T: side_grasp_score(T, centre),
        T_back,
        away,
        config=SearchConfig(particles=4, iterations=0, min_score=0.0),
        rng=rng,
    )
    assert none.status is SearchStatus.NO_GRASP and "workspace constraints" in none.reason


def test_detector_applies_the_configured_approach_azimuth():
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=1, voxel_size_m=0.005)
    clf = GraspClassifier(FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(12, 8, 12), image_size=24))
    search = SearchConfig(particles=24, iterations=3, min_score=0.0, max_grasps=24, nms_translation_m=0.0)
    bound = np.radians(40)
    det = GraspDetector(
        clf,
        DetectorConfig(
            search=search, table_height_m=0.0, approach_origin_xy=ORIGIN, max_approach_azimuth_rad=bound, chunk=32
        ),
    ).detect(scene.volume)
    assert len(det.poses) > 0
    ws = Workspace.around(scene.volume, approach_origin_xy=ORIGIN, max_approach_azimuth_rad=bound)
    assert ws.approach_azimuth_ok(det.poses).all()
    free = GraspDetector(clf, DetectorConfig(search=search, table_height_m=0.0, chunk=32)).detect(scene.volume)
    assert not ws.approach_azimuth_ok(free.poses).all()  # without the constraint some point elsewhere


def test_convergence_criterion_stops_a_flat_search_and_not_a_rising_one():
    """converge_patience p: stop once the mean of the best max_grasps scores rose <= eps over p iterations."""
    _scene, _centre, ws, _ = _setup()
    cfg = SearchConfig(particles=40, iterations=30, min_score=0.0, converge_patience=3, converge_eps=1e-3)
    init = sample_uniform(40, ws, rng=np.random.default_rng(3))
    flat = particle_search(lambda T: np.full(len(T), 0.5), init, ws, config=cfg, rng=np.random.default_rng(4))
    # Constant scores: the best-10 mean is 0.5 from the first scoring, so the search stops at iteration 3.
    assert flat.converged and flat.iterations_run == 3 and flat.evaluations == 4 * 40
    assert "converged after 3 iterations" in flat.reason
    assert len(flat.final_particles) == 40 and flat.status is SearchStatus.OK

    calls = []

    def rising(T):  # every scoring beats the last by 0.02: never converges
        calls.append(1)
        return np.full(len(T), min(1.0, 0.02 * len(calls)))

    full = particle_search(rising, init, ws, config=cfg, rng=np.random.default_rng(4))
    assert not full.converged and full.iterations_run == 30 and full.evaluations == 31 * 40
    off = particle_search(
        lambda T: np.full(len(T), 0.5),
        init,
        ws,
        config=SearchConfig(particles=40, iterations=30, min_score=0.0),
        rng=np.random.default_rng(4),
    )
    assert not off.converged and off.iterations_run == 30  # patience 0 (the default): the fixed count


def test_convergence_criterion_on_the_analytic_scorer_keeps_the_optimum():
    _scene, centre, ws, rng = _setup()
    init = sample_uniform(100, ws, rng=rng)
    cfg = SearchConfig(iterations=100, converge_patience=5, converge_eps=1e-3)
    res = particle_search(lambda T: side_grasp_score(T, centre), init, ws, config=cfg, rng=rng)
    assert res.converged and res.iterations_run < 100
    assert res.scores[0] > 0.85 and np.linalg.norm(res.poses[0, :3, 3] - centre) < 0.01


def test_bad_convergence_parameters_are_refused():
    with pytest.raises(GraspInputError, match="converge_patience"):
        SearchConfig(converge_patience=-1)
    with pytest.raises(GraspInputError, match="converge_eps"):
        SearchConfig(converge_eps=float("nan"))


def test_detector_honours_a_cpu_device_and_both_feature_backends():
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=1, voxel_size_m=0.005)
    clf = GraspClassifier(FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(12, 8, 12), image_size=24), device="cpu")
    search = SearchConfig(particles=16, iterations=2, min_score=0.0)
    dets = {}
    for backend in ("numba", "torch"):
        det = GraspDetector(clf, DetectorConfig(search=search, table_height_m=0.0, feature_backend=backend))
        assert det.device.type == "cpu"
        dets[backend] = det.detect(scene.volume)
        assert dets[backend].iterations == 2 and dets[backend].evaluations == 3 * 16
    # The same search: equal features up to rounding give equal ranked grasps.
    np.testing.assert_allclose(dets["numba"].poses, dets["torch"].poses, atol=1e-9)
    np.testing.assert_allclose(dets["numba"].scores, dets["torch"].scores, atol=1e-4)
    with pytest.raises(GraspInputError, match="feature_backend"):
        DetectorConfig(feature_backend="onnx")
    from glassloc_ros.grasp import FeatureExtractor

    with pytest.raises(GraspInputError, match="CPU only"):
        FeatureExtractor(scene.volume, clf.feature_config, device="cuda", backend="numba")


def test_particles_whose_move_was_rejected_keep_their_score_without_rescoring():
    _scene, centre, _free, rng = _setup()
    ws = Workspace.around(
        _scene.volume, table_height_m=0.0, approach_origin_xy=ORIGIN, max_approach_azimuth_rad=np.radians(45)
    )
    seen: list[np.ndarray] = []

    def score(T):
        seen.append(T.copy())
        return side_grasp_score(T, centre)

    init = sample_uniform(60, ws, rng=rng)
    cfg = SearchConfig(particles=60, iterations=10, sigma_r2=0.5, min_score=0.0)
    res = particle_search(score, init, ws, config=cfg, rng=np.random.default_rng(2))
    # sigma_r2 0.5 takes many steps out of the 45 deg bound: those particles keep pose and score, unscored.
    assert res.scored == sum(len(T) for T in seen) and res.scored < res.evaluations - 60
    # Their reused scores are the scorer's: the final particles' scores equal a fresh scoring.
    valid = ws.valid(res.final_particles, GripperGeometry())
    np.testing.assert_allclose(res.final_scores[valid], side_grasp_score(res.final_particles[valid], centre))
