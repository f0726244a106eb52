"""The emulator's scene source (renders at the FK pose of the trigger) and its --config path."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from glassloc_ros.arm import ARM_JOINTS, camera_pose
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.lytro import ClientConfig, LytroCapturer, LytroClient, PoseStamper
from glassloc_ros.lytro.quality import psnr_db
from glassloc_sim.lytro_emulator import server
from glassloc_sim.lytro_emulator.scene_source import (
    BRIDGE_BASE_XYZ_YAW,
    JointStatePose,
    SceneSource,
    SourceError,
    base_pose,
)
from glassloc_sim.render import render_lightfield
from glassloc_sim.scenes import load_scene

# Tiny: 3x3 views of 32^2 (a 400x400 raw), spp 2; same field of view as the full-size camera.
CAM = LightFieldCamera(width=32, height=32, fx=44.0, fy=44.0, cx=15.5, cy=15.5, grid=3)
# The 'left' capture viewpoint of config/fetch_bridge.yaml (torso + 7 arm joints): the arm looks at the table.
Q_LEFT = [0.3085, -0.3106, -0.5091, 2.1142, 1.5202, -1.4959, 2.16, 1.6646]


@pytest.fixture(scope="module")
def spec(request):
    return load_scene(request.config.rootpath / "config" / "scenes" / "scene_e.yaml")


def test_capture_is_rendered_at_the_fk_pose_of_the_trigger(spec, tmp_path):
    T_world_base = base_pose(BRIDGE_BASE_XYZ_YAW)
    pose = JointStatePose(T_world_base, wait_s=0.0)
    stamper = PoseStamper(camera_pose, list(ARM_JOINTS), T_world_base=T_world_base)
    for k in range(21):  # 10 Hz; the arm holds still at the viewpoint; both sides see the same joint states
        for buf in (pose.buffer, stamper.buffer):
            buf.add(k * 10**8, list(ARM_JOINTS), Q_LEFT)
    # The camera clock and the driver clock read a time between the samples (the pose is interpolated).
    source = SceneSource(spec, CAM, pose, spp=2, seed=7)
    emu = server.LytroEmulator(source, server.LensletGeometry.for_camera(CAM), clock=lambda: 1_550_000_000)
    with emu:
        client = LytroClient(ClientConfig(host="127.0.0.1", port=emu.port, io_timeout_s=60.0))  # renders meanwhile
        cap = LytroCapturer(client, tmp_path, clock=lambda: 1_550_000_000, stamper=stamper, pose_wait_s=0.0)
        res = cap.capture(label="left")
    assert res.success, res.reason
    lf = res.light_field
    assert lf.views.shape == (3, 3, 32, 32, 3) and lf.camera == CAM
    T_fk = T_world_base @ camera_pose(list(ARM_JOINTS), Q_LEFT)
    np.testing.assert_allclose(lf.T_world_cam, T_fk, atol=1e-9)
    ((stamp, T_rendered),) = source.history
    assert stamp == 1_550_000_000
    np.testing.assert_allclose(T_rendered, T_fk, atol=1e-9)
    # The decoded centre view matches a direct render at that pose (same seed), and not one 5 cm away.
    direct, _ = render_lightfield(spec, CAM, T_fk, spp=2, seed=7, ground_truth=False)
    moved = T_fk.copy()
    moved[:3, 3] += T_fk[:3, 0] * 0.05
    other, _ = render_lightfield(spec, CAM, moved, spp=2, seed=7, ground_truth=False)
    c = CAM.centre

    def smooth(img: np.ndarray) -> np.ndarray:  # spp 2 speckle is pixel-level; the lenslet round trip blurs it
        return cv2.GaussianBlur(img, (0, 0), 1.0)[4:-4, 4:-4]

    same = psnr_db(smooth(lf.views[c, c]), smooth(direct.views[c, c]))
    shifted = psnr_db(smooth(lf.views[c, c]), smooth(other.views[c, c]))
    print(f"centre view PSNR (sigma 1 px) vs the direct render {same:.1f} dB, vs a render 5 cm away {shifted:.1f} dB")
    assert same > 30.0 and same > shifted + 4.0


def test_no_pose_means_no_picture_and_a_reason(spec, tmp_path):
    pose = JointStatePose(wait_s=0.0)
    with pytest.raises(SourceError, match="no joint states"):
        pose(10**9)
    pose.add(0, list(ARM_JOINTS)[:3], Q_LEFT[:3])  # a joint state without the arm joints
    with pytest.raises(SourceError, match="missing joints"):
        pose(0)
    source = SceneSource(spec, CAM, JointStatePose(wait_s=0.0), spp=1)
    with server.LytroEmulator(source, server.LensletGeometry.for_camera(CAM)) as emu:
        cap = LytroCapturer(LytroClient(ClientConfig(host="127.0.0.1", port=emu.port, io_timeout_s=5.0)), tmp_path)
        res = cap.capture()
    assert not res.success and res.status.name == "NO_NEW_PICTURE"
    assert emu.trigger_stamps and not emu.records


def test_config_file_fills_defaults_and_the_command_line_wins(tmp_path, request):
    shipped = server.parse_args(["--config", str(request.config.rootpath / "config" / "lytro_emulator.yaml")])
    assert (shipped.port, shipped.width, shipped.chunk_limit) == (5678, 320, 65536)
    assert shipped.drop_after_bytes is None and shipped.corrupt_chunk is None  # -1 in the file: never
    conf = tmp_path / "emu.yaml"
    conf.write_text(
        "lytro_emulator:\n  ros__parameters:\n    width: 24\n    grid: 3\n    depth: 0.3\n    port: 6000\n"
        "    drop_after_bytes: 5000\n    drop_times: 2\n    chunk_limit: 4096\n"
    )
    args = server.parse_args(["--config", str(conf), "--port", "0"])
    assert (args.width, args.grid, args.depth, args.port, args.chunk_limit) == (24, 3, 0.3, 0, 4096)
    emu, close = server.build(args)
    try:
        assert emu.geometry.views == 5 and emu.geometry.decoded_width == 32
        assert emu.faults.drop_after_bytes == 5000 and emu.faults.drop_times == 2 and emu.chunk_limit == 4096
        with emu:  # the configured camera serves captures that decode (through the configured drops)
            client = LytroClient(ClientConfig(host="127.0.0.1", port=emu.port, io_timeout_s=5.0, retry_backoff_s=0.01))
            res = LytroCapturer(client, tmp_path).capture()
        assert res.success, res.reason
        assert res.light_field.views.shape == (3, 3, 24, 24, 3) and emu.faults.drop_times == 0
    finally:
        close()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("lytro_emulator:\n  ros__parameters:\n    widht: 24\n", "unknown keys"),
        ("other_node:\n  ros__parameters: {}\n", "no lytro_emulator"),
        ("lytro_emulator: [\n", "cannot read"),
    ],
)
def test_bad_config_files_are_refused(tmp_path, capsys, text, match):
    conf = tmp_path / "bad.yaml"
    conf.write_text(text)
    with pytest.raises(SystemExit) as exc:
        server.parse_args(["--config", str(conf)])
    assert exc.value.code == 2 and match in capsys.readouterr().err
    with pytest.raises(SystemExit):
        server.parse_args(["--ros"])  # --ros without --scene
