"""Pose stamping: joint states interpolated at the trigger time, FK of the shared robot model, hand-eye."""

from __future__ import annotations

import re

import numpy as np
import pytest

from glassloc_ros.arm import ARM_JOINTS, camera_pose
from glassloc_ros.lytro.pose import JointStateBuffer, PoseStamper, PoseStatus

NAMES = list(ARM_JOINTS)


def _q(t: float) -> np.ndarray:
    """A smooth arm motion (rad, m) at time t (s): every joint moving at up to about 0.5 rad/s."""
    base = np.array([0.2, 0.1, 0.3, 0.0, 1.2, 0.0, 0.8, 0.0])[: len(NAMES)]
    k = np.arange(len(NAMES))
    amp = np.where(np.array(NAMES) == "torso_lift_joint", 0.05, 0.3)
    return base + amp * np.sin(1.5 * t + k)


def test_stamped_pose_equals_fk_at_trigger_time_while_moving():
    buf = JointStateBuffer()
    T_world_base = np.eye(4)
    T_world_base[:3, 3] = [0.5, -0.2, 0.0]
    stamper = PoseStamper(camera_pose, NAMES, T_world_base=T_world_base, buffer=buf)
    rate_hz = 100.0
    for k in range(300):  # 3 s of /joint_states at 100 Hz
        t = k / rate_hz
        buf.add(int(t * 1e9), NAMES, _q(t))
    rng = np.random.default_rng(1234)
    worst = 0.0
    for trigger in rng.uniform(0.1, 2.9, 20):
        res = stamper.pose_at(int(trigger * 1e9))
        assert res.success, res.reason
        truth = T_world_base @ camera_pose(NAMES, _q(trigger))
        worst = max(worst, float(np.linalg.norm(res.T_world_cam[:3, 3] - truth[:3, 3])))
        R = res.T_world_cam[:3, :3].T @ truth[:3, :3]
        assert np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))) < 0.1
    print(f"worst stamped-pose position error: {worst * 1000:.3f} mm")
    assert worst < 1e-3
    # Taking the previous sample instead of interpolating is measurably worse at this speed and timing.
    hold = T_world_base @ camera_pose(NAMES, _q(1.00))
    truth = T_world_base @ camera_pose(NAMES, _q(1.0099))
    assert np.linalg.norm(hold[:3, 3] - truth[:3, 3]) > 1e-3


def test_statuses_instead_of_guesses():
    buf = JointStateBuffer()
    stamper = PoseStamper(camera_pose, NAMES, buffer=buf, max_gap_ns=50_000_000)
    assert stamper.pose_at(0).status is PoseStatus.NO_DATA
    buf.add(1_000_000_000, NAMES, _q(0))
    buf.add(1_010_000_000, NAMES, _q(0.01))
    buf.add(2_000_000_000, NAMES, _q(1.0))
    assert stamper.pose_at(500_000_000).status is PoseStatus.TOO_EARLY
    assert stamper.pose_at(3_000_000_000).status is PoseStatus.NOT_YET
    assert stamper.pose_at(1_500_000_000).status is PoseStatus.GAP
    assert stamper.pose_at(1_005_000_000).success
    buf.add(2_040_000_000, ["other"], [1.0])  # partial messages carry the other joints forward
    assert stamper.pose_at(2_020_000_000).success
    lonely = PoseStamper(camera_pose, [*NAMES, "no_such_joint"], buffer=buf)
    assert lonely.pose_at(1_005_000_000).status is PoseStatus.MISSING_JOINT
    with pytest.raises(ValueError):
        PoseStamper(camera_pose, NAMES, T_fk_cam=np.full((4, 4), np.nan))


def test_wait_for_after_wakes_up():
    import threading

    buf = JointStateBuffer()
    threading.Timer(0.05, lambda: buf.add(10, ["a"], [0.0])).start()
    assert buf.wait_for_after(5, timeout_s=2.0)
    assert not buf.wait_for_after(10, timeout_s=0.05)


def test_wait_for_start_needs_a_sample_at_or_before_the_clock():
    """Before a trigger: an empty buffer (a subscription not yet matched) is waited for; so is a clock behind
    the oldest stamp (sim time not started: 0), which is polled, not only read at each new sample."""
    import threading
    import time

    buf = JointStateBuffer()
    now = [5_000]
    assert not buf.wait_for_start(lambda: now[0], timeout_s=0.05)  # nothing received
    t0 = time.monotonic()
    threading.Timer(0.1, lambda: buf.add(4_000, ["a"], [0.0])).start()
    assert buf.wait_for_start(lambda: now[0], timeout_s=2.0)
    assert time.monotonic() - t0 >= 0.09
    later = JointStateBuffer()
    later.add(6_000, ["a"], [0.0])  # only stamps after the clock's now: a trigger now would be TOO_EARLY
    assert not later.wait_for_start(lambda: now[0], timeout_s=0.1)
    threading.Timer(0.1, lambda: now.__setitem__(0, 6_000)).start()  # the clock catches up, no new sample
    assert later.wait_for_start(lambda: now[0], timeout_s=2.0)


def test_failure_reasons_say_what_the_buffer_held():
    """A pose failure tells a stalled stream (a large gap) from a late one (a span ending before the trigger)."""
    buf = JointStateBuffer()
    stamper = PoseStamper(camera_pose, NAMES, buffer=buf, max_gap_ns=200_000_000)
    assert "buffer empty" in stamper.pose_at(0).reason
    for t in [0.0, 0.01, 0.02, 0.9, 0.91]:  # a 0.88 s stall between 0.02 and 0.9 s
        buf.add(int(t * 1e9), NAMES, _q(t))
    gap = stamper.pose_at(int(0.5e9))
    assert gap.status is PoseStatus.GAP
    assert "5 samples from -0.500 s to +0.410 s" in gap.reason and "bracketing gap 0.880 s" in gap.reason
    late = stamper.pose_at(int(2.0e9))
    assert late.status is PoseStatus.NOT_YET and "to -1.090 s" in late.reason and "largest gap 0.880 s" in late.reason
    # Arrivals are counted apart from stamps (a backlog: old stamps, recent arrivals); dropped samples count too.
    buf.add(int(0.5e9), NAMES, _q(0.5))  # out of order: dropped, but it arrived
    reason = stamper.pose_at(int(2.0e9)).reason
    m = re.search(r"6 received, the last (\d+\.\d+) s ago", reason)
    assert m and float(m.group(1)) < 1.0, reason
