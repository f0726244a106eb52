"""Driver pipeline against the camera emulator over loopback TCP: round trip, faults, nothing half-written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.lytro import CaptureStatus, ClientConfig, LytroCapturer, LytroClient, extended_camera
from glassloc_ros.lytro.lenslet import LensletGeometry
from glassloc_ros.lytro.quality import psnr_db
from glassloc_ros.lytro.synthetic import plane_lightfield
from glassloc_sim.lytro_emulator.server import FaultPlan, LytroEmulator

CAM = LightFieldCamera(width=32, height=32, fx=100.0, fy=100.0, cx=15.5, cy=15.5, baseline_m=2e-3)
GEOM = LensletGeometry.for_camera(CAM)
EXT = plane_lightfield(extended_camera(CAM), depth_m=0.3)
TRUTH = plane_lightfield(CAM, depth_m=0.3)


def _source(stamp_ns: int):
    return EXT


def _capturer(emu: LytroEmulator, tmp_path, **cfg) -> LytroCapturer:
    config = ClientConfig(host="127.0.0.1", port=emu.port, io_timeout_s=2.0, retry_backoff_s=0.01, chunk_size=8192)
    client = LytroClient(config, **cfg)
    return LytroCapturer(client, tmp_path, progress=lambda _m: None)


def _no_partial_files(path) -> None:
    assert not [p for p in path.iterdir() if p.name.startswith(".") or p.suffix == ".part"]


def test_round_trip_over_the_protocol(tmp_path):
    with LytroEmulator(_source, GEOM) as emu:
        cap = _capturer(emu, tmp_path)
        info = cap.client.camera_info()
        assert info.manufacturer == "Lytro, Inc."
        assert 0 < cap.client.battery_percent() <= 100
        res = cap.capture(label="left")
        assert res.success, res.reason
        lf = res.light_field
        assert lf.views.shape == (7, 7, 32, 32, 3) and lf.camera == CAM
        assert lf.extra["label"] == "left" and lf.capture_id.startswith("sha1-")
        # Saved before decoding, byte-identical to what the camera holds.
        assert Path(res.lfp_path).read_bytes() == emu.pictures[lf.capture_id]
        psnr = [psnr_db(lf.views[s, t], TRUTH.views[s, t]) for s in range(7) for t in range(7)]
        assert np.median(psnr) > 40
        assert cap.capture().success and len(emu.records) == 2
    _no_partial_files(tmp_path)


def test_dropped_connection_mid_download_is_resumed(tmp_path):
    faults = FaultPlan(drop_after_bytes=20000, drop_times=2)
    with LytroEmulator(_source, GEOM, faults=faults) as emu:
        cap = _capturer(emu, tmp_path)
        res = cap.capture()
        assert res.success, res.reason
        assert faults.drop_times == 0 and cap.client.reconnects >= 2
        assert Path(res.lfp_path).read_bytes() == emu.pictures[res.light_field.capture_id]
    _no_partial_files(tmp_path)


def test_persistent_drops_fail_with_a_reason(tmp_path):
    with LytroEmulator(_source, GEOM, faults=FaultPlan(drop_after_bytes=10000, drop_times=100)) as emu:
        cap = _capturer(emu, tmp_path, retries=2)
        res = cap.capture()
        assert res.status is CaptureStatus.CAMERA_UNREACHABLE
        assert "failed after 3 attempts" in res.reason
        # The capturer keeps working once the link is healthy again.
        emu.faults.drop_times = 0
        assert cap.capture().success
    _no_partial_files(tmp_path)


def test_corrupted_chunk_is_rejected_by_sha1_and_downloaded_again(tmp_path):
    faults = FaultPlan(corrupt_chunk=3, corrupt_times=1)
    with LytroEmulator(_source, GEOM, faults=faults) as emu:
        cap = _capturer(emu, tmp_path)
        res = cap.capture()
        assert res.success, res.reason
        rejected = list(tmp_path.glob("*.rejected-0.lfp"))
        assert len(rejected) == 1 and rejected[0].read_bytes() != emu.pictures[res.light_field.capture_id]
        emu.faults.corrupt_times = 10
        bad = cap.capture()
        assert bad.status is CaptureStatus.CORRUPT_FILE and "sha1" in bad.reason
    _no_partial_files(tmp_path)


def test_slow_camera_times_out_with_a_reason(tmp_path):
    with LytroEmulator(_source, GEOM) as emu:
        cap = _capturer(emu, tmp_path, io_timeout_s=0.2, retries=0)
        assert cap.capture().success  # calibrates while fast
        emu.faults.delay_s = 0.5
        res = cap.capture()
        assert res.status is CaptureStatus.CAMERA_TIMEOUT and "no data" in res.reason


def test_lost_picture_and_unreachable_camera(tmp_path):
    with LytroEmulator(_source, GEOM, faults=FaultPlan(lose_picture_times=1)) as emu:
        cap = _capturer(emu, tmp_path)
        assert cap.capture().status is CaptureStatus.NO_NEW_PICTURE
        port = emu.port
    cfg = ClientConfig(host="127.0.0.1", port=port, connect_timeout_s=0.5, retries=0)
    res = LytroCapturer(LytroClient(cfg), tmp_path).capture()
    assert res.status is CaptureStatus.CAMERA_UNREACHABLE


def test_emulator_refuses_non_loopback():
    with pytest.raises(ValueError, match="loopback"):
        LytroEmulator(_source, GEOM, host="0.0.0.0")


def test_captures_on_disk_decode_offline_into_the_published_light_fields(tmp_path):
    """The sidecar keeps the pose and stamp: the saved folder alone gives back each posed light field."""
    from glassloc_ros.arm import ARM_JOINTS, camera_pose
    from glassloc_ros.lightfield import LightField
    from glassloc_ros.lytro import PoseStamper
    from glassloc_ros.lytro.offline import CaptureFileError, convert_captures, load_capture, read_sidecar

    q = [0.3085, -0.3106, -0.5091, 2.1142, 1.5202, -1.4959, 2.16, 1.6646]
    stamper = PoseStamper(camera_pose, list(ARM_JOINTS))
    with LytroEmulator(_source, GEOM) as emu:
        cap = _capturer(emu, tmp_path / "captures")
        cap.stamper, cap.pose_wait_s = stamper, 0.0
        cap.clock = lambda: 1_500_000_000
        unposed = cap.capture(label="before the arm reported")  # no joint states yet: kept, but without a pose
        assert unposed.status is CaptureStatus.POSE_UNAVAILABLE
        for k in range(30):  # 10 Hz, the arm holding still
            stamper.buffer.add(1_000_000_000 + 100_000_000 * k, list(ARM_JOINTS), q)
        cap.clock = lambda: 2_500_000_000
        posed = cap.capture(label="left")
    assert posed.success, posed.reason
    meta = read_sidecar(Path(posed.lfp_path).with_suffix(".json"))
    assert meta["trigger_stamp_ns"] == 2_500_000_000 and meta["pose_source"] == "joint_states"
    assert meta["label"] == "left" and meta["joint_positions"] == pytest.approx(dict(zip(ARM_JOINTS, q, strict=True)))
    np.testing.assert_allclose(meta["T_world_cam"], posed.light_field.T_world_cam, atol=0)
    missing = Path(unposed.lfp_path).with_suffix(".json")
    assert read_sidecar(missing)["T_world_cam"] is None and "no joint states" in read_sidecar(missing)["pose_error"]
    with pytest.raises(CaptureFileError, match="no camera pose"):
        load_capture(missing)

    again = load_capture(Path(posed.lfp_path).with_suffix(".json"))
    lf = posed.light_field
    np.testing.assert_array_equal(again.views, lf.views)
    np.testing.assert_array_equal(again.T_world_cam, lf.T_world_cam)
    assert (again.stamp_ns, again.capture_id, again.frame_id, again.extra["label"]) == (
        lf.stamp_ns, lf.capture_id, lf.frame_id, "left",
    )  # fmt: skip
    written, skipped = convert_captures(tmp_path / "captures", tmp_path / "npz")
    assert [p.name for p in written] == [Path(posed.lfp_path).with_suffix(".npz").name]
    assert len(skipped) == 1 and "no camera pose" in skipped[0]
    replayed = LightField.load(written[0])  # what lightfield_player serves
    np.testing.assert_allclose(replayed.views, lf.views, atol=1e-6)
    np.testing.assert_array_equal(replayed.T_world_cam, lf.T_world_cam)
    assert replayed.stamp_ns == lf.stamp_ns and replayed.capture_id == lf.capture_id


def test_a_trigger_waits_for_the_first_joint_states_of_a_just_started_driver(tmp_path):
    """A driver just started (its /joint_states subscription matched a moment later) holds no joint state when the
    first capture comes: the trigger waits (up to pose_wait_s) for one stamped before it, instead of preceding the
    buffer ("trigger time is before the oldest buffered joint state"). With no joint states at all the capture
    fails saying so, and its picture stays on disk."""
    import threading
    import time

    from glassloc_ros.arm import ARM_JOINTS, camera_pose
    from glassloc_ros.lytro import PoseStamper

    q = [0.3085, -0.3106, -0.5091, 2.1142, 1.5202, -1.4959, 2.16, 1.6646]
    stamper = PoseStamper(camera_pose, list(ARM_JOINTS))
    stop = threading.Event()

    def joint_states(delay_s: float) -> None:  # 100 Hz from delay_s on, stamped when published (the clock's ns)
        if not stop.wait(delay_s):
            while not stop.wait(0.01):
                stamper.buffer.add(time.time_ns(), list(ARM_JOINTS), q)

    with LytroEmulator(_source, GEOM) as emu:
        cap = _capturer(emu, tmp_path)
        assert cap.capture().success  # calibrated (fixed pose): the next capture starts with the trigger
        cap.stamper, cap.pose_wait_s = stamper, 0.2
        alone = cap.capture(label="no joint states")
        assert alone.status is CaptureStatus.POSE_UNAVAILABLE
        assert "pose_wait_s = 0.2 s" in alone.reason and "no joint states received" in alone.reason, alone.reason
        assert Path(alone.lfp_path).read_bytes() == emu.pictures[Path(alone.lfp_path).stem]

        cap.pose_wait_s = 2.0
        publisher = threading.Thread(target=joint_states, args=(0.3,))
        publisher.start()
        try:
            res = cap.capture(label="first after start")
        finally:
            stop.set()
            publisher.join()
    assert res.success, res.reason
    assert 0.2 < res.timings["joint_states_wait_s"] < 2.0, res.timings
    np.testing.assert_allclose(res.light_field.T_world_cam, camera_pose(list(ARM_JOINTS), q), atol=1e-9)
    with pytest.raises(ValueError, match="pose_wait_s"):
        LytroCapturer(cap.client, tmp_path, pose_wait_s=float("nan"))
