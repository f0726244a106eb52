"""Renderer geometry, glass physics against Snell's law, ground truth and determinism (tiny renders)."""

import numpy as np
import pytest

from glassloc_ros.geometry import look_at
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_sim.render import GroundTruth, render_lightfield, select_variant
from glassloc_sim.render.lightfield import view_sensor_dict
from glassloc_sim.render.measure import estimate_shift
from glassloc_sim.render.mitsuba_scene import INTEGRATORS, integrator_dict
from glassloc_sim.scenes import LightingSpec, ObjectSpec, Pose, SceneSpec, TableSpec, TraySpec

pytestmark = pytest.mark.skipif(not select_variant().startswith("llvm"), reason="needs Mitsuba llvm variant")


def _empty_table(texture: str = "noise") -> SceneSpec:
    return SceneSpec(
        "plane", [], table=TableSpec(size_xy=(0.6, 0.6), texture=texture, texture_resolution=512),
        tray=TraySpec(enabled=False), lighting=LightingSpec(environment=1.0, area_light_radiance=0.0),
    )  # fmt: skip


def test_disparity_matches_camera_model_on_lambertian_plane():
    cam = LightFieldCamera(width=96, height=96, fx=160.0, fy=160.0, cx=47.5, cy=47.5, grid=3, baseline_m=1e-3)
    Z = 0.3
    T = look_at([0.0, 0.0, Z], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    lf, gt = render_lightfield(_empty_table(), cam, T, spp=32, seed=3)
    np.testing.assert_allclose(gt.depth, Z, atol=2e-4)  # GT of a fronto-parallel plane (0.1 mm lift)
    gray = lf.views.mean(-1)
    Dx, Dy = cam.disparity_per_step(Z - 1e-4)
    for s, t in [(1, 2), (1, 0), (0, 1), (2, 1), (0, 0), (2, 2)]:
        d = estimate_shift(gray[1, 1], gray[s, t])
        expected = np.array([(t - 1) * Dx, (s - 1) * Dy])
        assert np.abs(d - expected).max() < 0.05, (s, t, d, expected)


def test_ground_truth_depth_of_tilted_plane_is_analytic():
    cam = LightFieldCamera(width=40, height=30, fx=50.0, fy=50.0, cx=19.5, cy=14.5, grid=3)
    T = look_at([0.1, -0.3, 0.35], [0.0, 0.0, 0.0])
    spec = _empty_table()
    spec.table.size_xy = (3.0, 3.0)
    _, gt = render_lightfield(spec, cam, T, spp=1, seed=0)
    for s, t in [(0, 0), (1, 1), (2, 1)]:
        o, d = cam.pixel_rays(s, t)
        o_w = T[:3, :3] @ o + T[:3, 3]
        d_w = d @ T[:3, :3].T
        depth_top = -o_w[2] / d_w[..., 2]
        np.testing.assert_allclose(gt.depth[s, t], depth_top, rtol=1e-5)
        assert np.all(gt.object_id[s, t] == -1) and not gt.glass_mask.any()


def _one_cup() -> SceneSpec:
    spec = _empty_table("wood")
    spec.objects = [ObjectSpec("tall_cup", Pose((0.0, 0.0, 1e-4)), 1)]
    spec.__post_init__()
    return spec


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_glass_refracts_and_ground_truth_sees_it(tmp_path, integrator):
    cam = LightFieldCamera(width=48, height=48, fx=60.0, fy=60.0, cx=23.5, cy=23.5, grid=1)
    T = look_at([0.0, -0.3, 0.3], [0.0, 0.0, 0.06])
    spec = _one_cup()
    kw = {"spp": 64, "integrator": integrator}
    lf, gt = render_lightfield(spec, cam, T, seed=1, **kw)
    assert lf.extra["integrator"] == integrator
    bare, _ = render_lightfield(spec, cam, T, seed=1, include_glass=False, **kw)
    bare2, _ = render_lightfield(spec, cam, T, seed=2, include_glass=False, **kw)
    m = gt.glass_mask[0, 0]
    assert 0.05 < m.mean() < 0.6
    assert set(np.unique(gt.object_id)) == {-1, 0, 1}
    assert gt.glass_interfaces[0, 0][m].min() >= 2  # a closed glass wall is entered and left
    assert np.all(gt.depth_opaque[0, 0][m] > gt.depth[0, 0][m])
    diff = np.abs(lf.views - bare.views).mean(-1)[0, 0]
    noise = np.abs(bare2.views - bare.views).mean(-1)[0, 0]
    assert diff[m].mean() > 2.5 * noise[m].mean(), (diff[m].mean(), noise[m].mean())
    # Round trip of both files.
    lf2 = LightField.load(lf.save(tmp_path / "lf.npz"))
    gt2 = GroundTruth.load(gt.save(tmp_path / "lf.gt.npz"))
    np.testing.assert_array_equal(lf2.views, lf.views)
    np.testing.assert_array_equal(gt2.depth, gt.depth)
    assert gt2.world_meshes()[0][1] == "tall_cup"


def _trace_sphere_2d(x_img: np.ndarray, centre_z: float, radius: float, ior: float, plane_z: float) -> np.ndarray:
    """Analytic: x where the ray through normalised image x (camera at origin, +z) lands on z = plane_z."""
    d = np.stack([x_img, np.zeros_like(x_img), np.ones_like(x_img)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    c = np.array([0.0, 0.0, centre_z])

    def hit(o, d, far):
        oc = o - c
        b = np.einsum("ij,ij->i", oc, d)
        disc = b**2 - (np.einsum("ij,ij->i", oc, oc) - radius**2)
        root = np.sqrt(np.maximum(disc, 0))
        return o + d * (-b + root if far else -b - root)[:, None], disc > 0

    def refract(d, n, eta):  # n opposes d; eta = n1 / n2
        cos_i = -np.einsum("ij,ij->i", d, n)
        k = 1 - eta**2 * (1 - cos_i**2)
        return eta * d + (eta * cos_i - np.sqrt(np.maximum(k, 0)))[:, None] * n

    o = np.zeros_like(d)
    p1, inside = hit(o, d, far=False)
    n1 = (p1 - c) / radius
    d1 = refract(d, n1, 1 / ior)
    p2, _ = hit(p1, d1, far=True)
    n2 = -(p2 - c) / radius
    d2 = refract(d1, n2, ior)
    x = p2[:, 0] + d2[:, 0] * (plane_z - p2[:, 2]) / d2[:, 2]
    straight = d[:, 0] * plane_z / d[:, 2]
    return np.where(inside, x, straight)


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_glass_sphere_displaces_edge_as_snell_predicts(integrator):
    import mitsuba as mi

    W, H, fx = 160, 9, 400.0
    cam = LightFieldCamera(width=W, height=H, fx=fx, fy=fx, cx=79.5, cy=4.0, grid=1)
    zc, r, ior, zb, xe = 0.5, 0.05, 1.5, 0.8, 0.02
    lamp = np.diag([0.5, -0.5, -1.0, 1.0])
    lamp[:3, 3] = [xe + 0.5, 0.0, zb]
    scene = mi.load_dict(
        {
            "type": "scene",
            "integrator": integrator_dict(integrator, max_depth=8),
            "ball": {"type": "sphere", "center": [0, 0, zc], "radius": r,
                "bsdf": {"type": "dielectric", "int_ior": ior}},
            "edge": {"type": "rectangle", "to_world": mi.ScalarTransform4f(lamp.tolist()),
                "emitter": {"type": "area"}},
        }
    )  # fmt: skip
    sensor = mi.load_dict(view_sensor_dict(cam, np.eye(4), 0, 0, spp=256))
    row = np.asarray(mi.render(scene, sensor=sensor, seed=5))[int(cam.cy), :, 0]
    # Predicted coverage of the bright half-plane over each pixel (64 sub-samples across the pixel).
    sub = (np.arange(W)[:, None] + (np.arange(64) + 0.5)[None, :] / 64 - 0.5 - cam.cx) / fx
    xb = _trace_sphere_2d(sub.ravel(), zc, r, ior, zb).reshape(W, 64)
    cover = (xb > xe).mean(1)
    inside = np.abs(np.arange(W) - cam.cx) < fx * r / zc * 0.9

    def crossings(y, level):
        s = y - level
        k = np.nonzero((s[:-1] * s[1:] < 0) & inside[:-1] & inside[1:])[0]
        return k + s[k] / (s[k] - s[k + 1])

    pred = crossings(cover, 0.5)
    level = 0.5 * row[inside & (cover > 0.99)].mean()
    seen = crossings(row, level)
    assert len(pred) >= 1 and len(seen) == len(pred), (pred, seen)
    np.testing.assert_allclose(seen, pred, atol=0.35)
    # Without refraction the edge would be seen far from where it is.
    assert np.abs(pred - (cam.cx + fx * xe / zb)).min() > 5


def test_same_seed_same_arrays_other_seed_differs():
    cam = LightFieldCamera(width=24, height=24, fx=30.0, fy=30.0, cx=11.5, cy=11.5, grid=3)
    T = look_at([0.0, -0.3, 0.3], [0.0, 0.0, 0.06])
    spec = _one_cup()
    a, ga = render_lightfield(spec, cam, T, spp=4, seed=9)
    b, gb = render_lightfield(spec, cam, T, spp=4, seed=9)
    c, _ = render_lightfield(spec, cam, T, spp=4, seed=10, ground_truth=False)
    np.testing.assert_array_equal(a.views, b.views)
    np.testing.assert_array_equal(ga.depth, gb.depth)
    assert not np.array_equal(a.views, c.views)
    # Views have independent noise: no two views are identical.
    assert not np.array_equal(a.views[0, 0], a.views[0, 1])


def test_batched_views_match_one_render_per_view():
    # Small budgets force several view chunks and sample passes; the expectation must not change, and
    # repeated renders are bit-identical (film sums of 1 or 2^k >= 4 samples per pass).
    from glassloc_sim.render import render_views

    cam = LightFieldCamera(
        width=20,
        height=20,
        fx=25.0,
        fy=25.0,
        cx=9.5,
        cy=9.5,
        grid=3,
        baseline_m=0.03,
        focal_plane_depth_m=10.0,
    )
    T = look_at([0.0, -0.3, 0.3], [0.0, 0.0, 0.06])
    spec = _one_cup()
    one = render_views(spec, cam, T, spp=16, seed=1, batch=False)
    one2 = render_views(spec, cam, T, spp=16, seed=2, batch=False)
    bat = render_views(spec, cam, T, spp=16, seed=1, max_samples_per_pass=20 * 20 * 4)  # 3 chunks x 16 passes
    bat2 = render_views(spec, cam, T, spp=16, seed=1, max_samples_per_pass=20 * 20 * 4)
    np.testing.assert_array_equal(bat2, render_views(spec, cam, T, spp=16, seed=1, max_samples_per_pass=20 * 20 * 4))
    np.testing.assert_array_equal(bat, bat2)
    noise = np.abs(one - one2).mean(axis=(2, 3, 4))
    diff = np.abs(bat - one).mean(axis=(2, 3, 4))
    assert np.all(diff < 1.5 * noise), (diff, noise)
    # Every view keeps its own geometry: a batched view is closer to the same view than to another (3 cm baseline).
    for a, b in [((1, 0), (1, 2)), ((0, 1), (2, 1)), ((2, 2), (0, 0))]:
        assert np.abs(bat[a] - one[a]).mean() < 0.8 * np.abs(bat[a] - one[b]).mean(), (a, b)
