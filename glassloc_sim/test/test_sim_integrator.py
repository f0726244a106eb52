"""The ``glass`` integrator: analytic Fresnel transmission of shadow rays, agreement with ``path`` without glass."""

import numpy as np
import pytest

from glassloc_ros.geometry import look_at
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.render import RenderError, render_lightfield, select_variant
from glassloc_sim.render.mitsuba_scene import integrator_dict
from glassloc_sim.scenes import LightingSpec, ObjectSpec, Pose, SceneSpec, TableSpec, TraySpec

pytestmark = pytest.mark.skipif(not select_variant().startswith("llvm"), reason="needs Mitsuba llvm variant")


def _slab_scene(integrator: str, ior: float, albedo: float = 0.5, sun=(0.0, 0.0, -1.0)):
    """Diffuse floor z=0 under a 2 cm glass slab (x in [0, 0.6]) at z=0.3, lit by a straight-down sun (1 W/m^2).

    An orthographic camera looks straight down, so every interface is at normal incidence.
    """
    import mitsuba as mi

    return mi.load_dict(
        {
            "type": "scene",
            "integrator": integrator_dict(integrator, max_depth=8),
            "sun": {"type": "directional", "direction": list(sun), "irradiance": {"type": "rgb", "value": 1.0}},
            "floor": {
                "type": "rectangle",
                "to_world": mi.ScalarTransform4f().scale(2.0),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}},
            },
            "slab": {
                "type": "cube",
                "to_world": mi.ScalarTransform4f().translate([0.3, 0.0, 0.3]).scale([0.3, 0.3, 0.01]),
                "bsdf": {"type": "dielectric", "int_ior": ior},
            },
            "sensor": {
                "type": "orthographic",
                "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0]),
                "film": {"type": "hdrfilm", "width": 40, "height": 40, "rfilter": {"type": "box"}},
                "sampler": {"type": "independent", "sample_count": 64},
            },
        }
    )


@pytest.mark.parametrize("ior", [1.5, 2.0])
def test_shadow_rays_cross_glass_with_fresnel_transmittance(ior):
    import mitsuba as mi

    albedo = 0.5
    R = ((ior - 1) / (ior + 1)) ** 2  # normal-incidence Fresnel reflectance
    T = 1 - R
    # Camera path through the slab: T^2 with internal bounces T^2 / (1 - R^2); shadow ray: T^2 (no bounces).
    expected = albedo / np.pi * T**2 / (1 - R**2) * T**2
    img = np.asarray(mi.render(_slab_scene("glass", ior), seed=3))[..., 0]
    x = (np.arange(40) + 0.5) / 20 - 1  # world x of the pixel columns (the image is not mirrored in x)
    xs = x if img[:, x < -0.1].std() < 1e-3 else -x
    lit = img[:, xs < -0.1].mean()
    under = img[15:25][:, (xs > 0.1) & (xs < 0.5)].mean()
    assert lit == pytest.approx(albedo / np.pi, rel=1e-4)
    assert under / lit == pytest.approx(expected / (albedo / np.pi), abs=0.01)
    # The stock path tracer cannot reach a delta sun through glass: the floor under the slab is black.
    img_p = np.asarray(mi.render(_slab_scene("path", ior), seed=3))[..., 0]
    assert img_p[15:25][:, (xs > 0.1) & (xs < 0.5)].mean() < 0.03 * lit


def _fresnel(cos_i: float, ior: float) -> float:
    """Unpolarised Fresnel reflectance of an air -> glass interface."""
    sin_t = np.sqrt(1 - cos_i**2) / ior
    cos_t = np.sqrt(1 - sin_t**2)
    rs = (cos_i - ior * cos_t) / (cos_i + ior * cos_t)
    rp = (ior * cos_i - cos_t) / (ior * cos_i + cos_t)
    return 0.5 * (rs**2 + rp**2)


def test_oblique_shadow_rays_are_not_blocked_by_spurious_internal_reflection():
    import mitsuba as mi

    # Sun 50 deg from vertical (beyond the 41.8 deg critical angle of ior 1.5 for an unrefracted exit ray).
    th = np.radians(50.0)
    img = np.asarray(mi.render(_slab_scene("glass", 1.5, sun=(-np.sin(th), 0.0, -np.cos(th))), seed=3))[..., 0]
    x = (np.arange(40) + 0.5) / 20 - 1
    xs = x if img[:, x > 0.7].std() < 1e-3 else -x  # x > 0.7: lit floor, seen without the slab in between
    lit = img[:, xs > 0.7].mean()
    assert lit == pytest.approx(0.5 / np.pi * np.cos(th), rel=1e-4)
    # Floor at x in [-0.3, -0.05] lies in the slab's shadow but is seen directly: ratio = T(50 deg)^2.
    shadow = img[15:25][:, (xs > -0.3) & (xs < -0.05)].mean()
    assert shadow / lit == pytest.approx((1 - _fresnel(np.cos(th), 1.5)) ** 2, abs=0.01)


def _table(objects: list[ObjectSpec]) -> SceneSpec:
    spec = SceneSpec(
        "t", objects, table=TableSpec(size_xy=(0.6, 0.6), texture="wood", texture_resolution=256),
        tray=TraySpec(enabled=True, pose=Pose((0.0, 0.2, 0.0))),
        lighting=LightingSpec(environment=0.6, area_light_radiance=6.0),
    )  # fmt: skip
    return spec


def test_without_glass_it_converges_to_the_stock_path_tracer():
    cam = LightFieldCamera(width=24, height=24, fx=30.0, fy=30.0, cx=11.5, cy=11.5, grid=1)
    T = look_at([0.0, -0.3, 0.3], [0.0, 0.05, 0.0])
    spec = _table([])
    a, _ = render_lightfield(spec, cam, T, spp=256, seed=1, integrator="glass", ground_truth=False)
    b, _ = render_lightfield(spec, cam, T, spp=256, seed=2, integrator="path", ground_truth=False)
    c, _ = render_lightfield(spec, cam, T, spp=256, seed=3, integrator="path", ground_truth=False)
    # Same expectation: the glass-vs-path difference is no larger than path-vs-path noise.
    noise = np.abs(b.views - c.views).mean()
    assert np.abs(a.views - b.views).mean() < 1.3 * noise
    assert abs(a.views.mean() - b.views.mean()) < 0.2 * noise


def test_glass_integrator_is_deterministic_and_rejects_unknown_names():
    cam = LightFieldCamera(width=16, height=16, fx=20.0, fy=20.0, cx=7.5, cy=7.5, grid=3)
    T = look_at([0.0, -0.3, 0.3], [0.0, 0.0, 0.05])
    spec = _table([ObjectSpec("short_cup", Pose((0.0, 0.0, 1e-4)), 1)])
    spec.__post_init__()
    a, _ = render_lightfield(spec, cam, T, spp=4, seed=5, ground_truth=False)
    b, _ = render_lightfield(spec, cam, T, spp=4, seed=5, ground_truth=False)
    np.testing.assert_array_equal(a.views, b.views)
    assert a.extra["integrator"] == "glass"  # the default
    with pytest.raises(RenderError, match="integrator"):
        render_lightfield(spec, cam, T, spp=1, integrator="bdpt")


def test_variance_reduction_keeps_the_expectation_and_lowers_noise():
    import mitsuba as mi

    from glassloc_sim.render.integrator import register_glass_integrator
    from glassloc_sim.render.lightfield import view_sensor_dict
    from glassloc_sim.render.mitsuba_scene import scene_dict

    cam = LightFieldCamera(width=20, height=20, fx=40.0, fy=40.0, cx=9.5, cy=9.5, grid=1)
    T = look_at([0.0, -0.25, 0.25], [0.0, 0.0, 0.04])
    spec = _table([ObjectSpec("tall_cup", Pose((0.0, 0.0, 1e-4)), 1)])
    spec.__post_init__()

    def render(on: bool, spp: int, seed: int) -> np.ndarray:
        d, _ = scene_dict(spec)
        d["integrator"] = {
            "type": register_glass_integrator(), "max_depth": 12,
            "sample_all_emitters": on, "split_reflection": on,
        }  # fmt: skip
        sensor = mi.load_dict(view_sensor_dict(cam, T, 0, 0, spp=spp))
        return np.asarray(mi.render(mi.load_dict(d, optimize=False), sensor=sensor, seed=seed))[..., :3]

    on_ref, off_ref, off_ref2 = render(True, 512, 1), render(False, 512, 2), render(False, 512, 3)
    ref_noise = np.abs(off_ref - off_ref2).mean()
    assert np.abs(on_ref - off_ref).mean() < 1.3 * ref_noise
    assert abs(on_ref.mean() - off_ref.mean()) < 0.2 * ref_noise
    rmse_on = np.sqrt(((render(True, 8, 4) - on_ref) ** 2).mean())
    rmse_off = np.sqrt(((render(False, 8, 4) - off_ref) ** 2).mean())
    assert rmse_on < 0.9 * rmse_off, (rmse_on, rmse_off)


def test_scalar_variant_falls_back_to_the_stock_path_tracer():
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    code = (
        "import warnings; warnings.simplefilter('error')\n"
        "from glassloc_sim.render.mitsuba_scene import effective_integrator, select_variant\n"
        "assert select_variant() == 'scalar_rgb'\n"
        "assert effective_integrator('path') == 'path'\n"
        "try:\n    effective_integrator('glass')\nexcept UserWarning as w:\n    print('warned:', w)\n"
        "warnings.simplefilter('ignore'); print(effective_integrator('glass'))\n"
    )
    env = {**os.environ, "GLASSLOC_MI_VARIANT": "scalar_rgb"}
    env["PYTHONPATH"] = os.pathsep.join(
        [str(root / "glassloc_sim"), str(root / "glassloc_ros"), env.get("PYTHONPATH", "")]
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "warned:" in out.stdout and out.stdout.strip().endswith("path")
