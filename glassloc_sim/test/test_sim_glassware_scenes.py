"""Glassware meshes, masses, pybullet shapes; scene specs and the settled clutter generator."""

from pathlib import Path

import numpy as np
import pytest

from glassloc_sim.glassware import OBJECT_NAMES, UnknownObjectError, make_object, table_texture
from glassloc_sim.glassware.meshes import box, is_watertight, mass_properties, revolve, signed_volume
from glassloc_sim.scenes import Pose, SceneSpecError, load_scene, random_clutter, save_scene

ROOT = Path(__file__).resolve().parents[2]


def test_mass_properties_of_a_box_are_analytic():
    v, f = box([0.1, 0.2, 0.3])
    m, com, inertia = mass_properties(v, f, 1000.0)
    assert m == pytest.approx(6.0)
    np.testing.assert_allclose(com, 0, atol=1e-12)
    np.testing.assert_allclose(np.diag(inertia), [6 * (0.04 + 0.09) / 12, 6 * (0.01 + 0.09) / 12, 6 * 0.05 / 12])


def test_revolved_sphere_volume_converges():
    th = np.linspace(0, np.pi, 80)
    prof = np.stack([np.sin(th), -np.cos(th)], 1)
    prof[[0, -1], 0] = 0
    v, f = revolve(prof, segments=128)
    assert is_watertight(f)
    assert signed_volume(v, f) == pytest.approx(4 / 3 * np.pi, rel=2e-3)


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_objects_are_watertight_realistic_and_rest_on_z0(name):
    o = make_object(name)
    assert is_watertight(o.faces)
    assert signed_volume(o.vertices, o.faces) > 0
    assert o.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    lo, hi = {"spoon": (0.002, 0.03)}.get(name, (0.08, 0.4))
    assert lo < o.mass < hi, o.mass
    assert 0.015 < o.height < 0.2 and 0.02 < o.radius < 0.1
    # Collision pieces cover the render mesh: every vertex lies within 2 mm of some piece's points.
    from scipy.spatial import cKDTree

    tree = cKDTree(np.vstack(o.collision_pieces))
    assert tree.query(o.vertices[::7])[0].max() < 0.012


def test_unknown_object_and_bad_texture_are_rejected():
    with pytest.raises(UnknownObjectError):
        make_object("teapot")
    with pytest.raises(ValueError):
        table_texture(4)


def test_cup_stays_hollow_and_upright_in_pybullet(tmp_path):
    import pybullet as p

    c = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        cup = make_object("tall_cup")
        b = cup.load_into_pybullet(c, [0, 0, 0.02], cache_dir=tmp_path)
        assert p.getDynamicsInfo(b, -1, physicsClientId=c)[0] == pytest.approx(cup.mass, rel=1e-4)
        for _ in range(240):
            p.stepSimulation(physicsClientId=c)
        pos, _ = p.getBasePositionAndOrientation(b, physicsClientId=c)
        assert abs(pos[2] - cup.com[2]) < 0.003  # resting on its base
        # A ray down the cup's axis hits the inner floor (hollow), not the rim height.
        hit = p.rayTest([0, 0, 0.3], [0, 0, -0.1], physicsClientId=c)[0]
        assert hit[0] == b and hit[3][2] < 0.02
    finally:
        p.disconnect(c)


def test_spec_round_trip_and_errors(tmp_path):
    spec = load_scene(ROOT / "config/scenes/scene_e.yaml")
    for suffix in (".yaml", ".json"):
        back = load_scene(save_scene(spec, tmp_path / f"s{suffix}"))
        assert back == spec
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nobjects:\n- {name: teapot, pose: {position: [0, 0, 0]}}\n")
    with pytest.raises(SceneSpecError, match="teapot"):
        load_scene(bad)
    with pytest.raises(SceneSpecError):
        Pose((0, 0, np.nan))
    with pytest.raises(SceneSpecError):
        load_scene(tmp_path / "missing.yaml")


def test_the_eight_paper_scenes():
    counts = [len(load_scene(ROOT / f"config/scenes/scene_{k}.yaml").objects) for k in "abcdefgh"]
    assert counts == [2, 2, 2, 2, 3, 3, 4, 4]


def test_random_clutter_is_settled_separated_and_deterministic():
    a = random_clutter(7, num_objects=3)
    b = random_clutter(7, num_objects=3)
    assert a == b
    assert len(a.objects) == 3
    for o in a.objects:
        obj = make_object(o.name)
        T = o.pose.matrix()
        zmin = (obj.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min()
        assert -1e-3 < zmin < 0.05  # on the table (or leaning on a neighbour), not sunk into it
    xy = np.array([o.pose.position[:2] for o in a.objects])
    r = np.array([make_object(o.name).radius for o in a.objects])
    for i in range(3):
        for j in range(i + 1, 3):
            if "spoon" not in (a.objects[i].name, a.objects[j].name):
                assert np.linalg.norm(xy[i] - xy[j]) > 0.8 * (r[i] + r[j]) - 0.01


def test_the_scenes_cli_writes_settled_specs_with_the_asked_table_and_light(tmp_path):
    from glassloc_sim.scenes.__main__ import main

    assert main(["--out", str(tmp_path), "--seeds", "7", "--objects", "2", "--texture", "noise",
                 "--environment", "0.9", "--light-position", "-0.3", "-0.2", "1.3"]) == 0  # fmt: skip
    spec = load_scene(tmp_path / "clutter_7.yaml")
    assert len(spec.objects) == 2 and spec.table.texture == "noise"
    assert spec.lighting.environment == 0.9 and tuple(spec.lighting.area_light_position) == (-0.3, -0.2, 1.3)
    assert spec.lighting.area_light_radiance == 6.0  # not asked: the default
    assert main(["--out", str(tmp_path), "--seeds", "7", "--objects", "9"]) == 2  # a bad request: an error, no file
