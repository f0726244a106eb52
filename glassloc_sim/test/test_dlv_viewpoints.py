"""The capture viewpoints of the deployed-volume benchmark: where they look from, and that the arm reaches them."""

from __future__ import annotations

import numpy as np

from glassloc_sim.benchmarks.dlv import DEPLOYED_SETS, RING, deployed_settings, viewpoint_moves, viewpoint_poses_world


def test_ring_viewpoints_look_at_the_box_centre_from_half_a_metre_45_degrees_down():
    poses = viewpoint_poses_world(RING)
    azimuths = []
    for name in RING:
        T = poses[name]
        eye, forward = T[:3, 3], T[:3, 2]
        # the optical axis passes 3 cm above the table centre (world origin, table top z = 0), 0.5 m away
        t = -(eye[2] - 0.03) / forward[2]
        np.testing.assert_allclose(eye + t * forward, [0.0, 0.0, 0.03], atol=2e-3)
        assert abs(t - 0.5) < 2e-3
        assert abs(np.degrees(np.arcsin(-forward[2])) - 45.0) < 0.5
        azimuths.append(np.degrees(np.arctan2(eye[0], -eye[1])))  # 0 = from the robot's side (world -y)
    np.testing.assert_allclose(sorted(azimuths), [-60, -36, -12, 12, 36, 60], atol=0.5)


def test_every_viewpoint_set_is_reached_collision_free():
    _, sets, _, _ = deployed_settings()  # the measured sets and the simulated graph's own
    moves = viewpoint_moves(sets)
    assert set(moves) == set(sets) >= set(DEPLOYED_SETS)
    for name, m in moves.items():
        assert m["all_reached"], (name, m["move_seconds"])
        assert 0 < m["total_move_seconds"] < 60
