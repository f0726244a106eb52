"""The capture pipeline of the Lytro driver (ROS-free): trigger, download, save, decode, stamp.

Order matters: with a joint-state pose source the trigger first waits (up to ``pose_wait_s``) until the buffered
joint states reach back to the clock's now, so the trigger is never before the oldest of them; the trigger time is
taken just before the shutter command; every downloaded .lfp is written to disk atomically (temporary file +
rename) before it is parsed, so nothing captured is lost and no reader ever sees a half-written file; a file whose
sha1 does not verify is kept as ``<id>.rejected-<n>.lfp`` and the picture is downloaded again
(``integrity_retries`` times). Once the pose is known (or known to be missing), a sidecar ``<id>.json`` beside the
.lfp records the trigger time, the frames and ``T_world_cam`` (or why there is none), so a capture on disk can be
decoded into a posed light field offline (:mod:`glassloc_ros.lytro.offline`). Every failure is a
:class:`CaptureResult` with a status and a reason; the caller (the node) reports it and keeps serving.
"""

from __future__ import annotations

import enum
import json
import logging
import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glassloc_ros.fileio import atomic_write
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lytro.capture import LytroCalibration
from glassloc_ros.lytro.client import LytroClient
from glassloc_ros.lytro.errors import (
    CameraConnectionError,
    CameraTimeoutError,
    DecodeError,
    LfpFormatError,
    LfpIntegrityError,
    ProtocolError,
)
from glassloc_ros.lytro.pose import PoseStamper

_log = logging.getLogger(__name__)


class CaptureStatus(enum.Enum):
    OK = "ok"
    CAMERA_UNREACHABLE = "camera unreachable"
    CAMERA_TIMEOUT = "camera timed out"
    PROTOCOL_ERROR = "camera answered a malformed message"
    NO_NEW_PICTURE = "the camera reported no new picture after the trigger"
    CORRUPT_FILE = "downloaded file failed its integrity check"
    DECODE_FAILED = "the capture could not be decoded"
    POSE_UNAVAILABLE = "no camera pose at the trigger time"


@dataclass
class CaptureResult:
    status: CaptureStatus
    reason: str = ""
    light_field: LightField | None = None
    lfp_path: str = ""
    lfp_bytes: bytes = b""
    timings: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status is CaptureStatus.OK


_SAFE = re.compile(r"[^A-Za-z0-9_.-]")

#: Default ``pose_wait_s`` (s). A driver restarted on the shared 2-core test machine got its first joint state 1.6 s
#: into its first capture (discovery of the publisher); an answer from a running driver does not wait at all.
POSE_WAIT_S = 5.0

#: ``format`` of the capture sidecars (``<id>.json`` beside ``<id>.lfp``).
CAPTURE_SIDECAR_FORMAT = "glassloc-lytro-capture/1"


class LytroCapturer:
    """Owns the client, the calibration and the save folder; one :meth:`capture` at a time.

    Parameters
    ----------
    client : LytroClient
    save_dir : path
        Where .lfp files (and the calibration) are written.
    clock : callable() -> int
        Trigger timestamps (ns); the node passes its ROS clock (sim time aware).
    stamper : PoseStamper, optional
        Camera pose from joint states; without one, ``fixed_T_world_cam`` is used.
    camera : LightFieldCamera, optional
        Intrinsics of the kept views; default: those in each capture's metadata.
    pose_wait_s : float
        The longest each of a capture's two joint-state waits takes: before the trigger, until the buffer reaches
        back to the clock's now; after the download, until it holds a sample after the trigger time.
    """

    def __init__(
        self,
        client: LytroClient,
        save_dir: str | os.PathLike,
        *,
        clock: Callable[[], int] = time.time_ns,
        stamper: PoseStamper | None = None,
        fixed_T_world_cam: np.ndarray | None = None,
        camera: LightFieldCamera | None = None,
        frame_id: str = "lf_camera_optical",
        world_frame_id: str = "world",
        integrity_retries: int = 2,
        pose_wait_s: float = POSE_WAIT_S,
        progress: Callable[[str], None] | None = None,
    ) -> None:
        self.client = client
        self.save_dir = Path(save_dir)
        self.clock = clock
        self.stamper = stamper
        self.fixed_T_world_cam = np.eye(4) if fixed_T_world_cam is None else np.asarray(fixed_T_world_cam)
        self.camera = camera
        self.frame_id = frame_id
        self.world_frame_id = world_frame_id
        self.integrity_retries = integrity_retries
        if not (math.isfinite(pose_wait_s) and pose_wait_s >= 0):
            raise ValueError(f"pose_wait_s must be a finite number of seconds >= 0, got {pose_wait_s}")
        self.pose_wait_s = float(pose_wait_s)
        self.progress = progress or (lambda msg: _log.info("%s", msg))
        self.calibration: LytroCalibration | None = None

    def _calibrate(self) -> None:
        if self.calibration is not None:
            return
        self.progress("downloading calibration (white image)")
        data = self.client.download_calibration()
        atomic_write(self.save_dir / "calibration.lfp", data)
        self.progress("calibrating the lens grid from the white image")
        self.calibration = LytroCalibration(data)
        g = self.calibration.grid
        self.progress(f"lens grid: {g.lenses_used} lenses, rms residual {g.rms_residual_px:.3f} px")

    def capture(self, label: str = "") -> CaptureResult:
        """Trigger, download, save, decode and stamp one light field (never raises for camera trouble)."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        try:
            self._calibrate()
            unstarted = self._wait_for_joint_states(timings)
            before = {r.picture_id for r in self.client.picture_list()}
            trigger_ns = int(self.clock())
            self.progress("triggering the camera")
            self.client.take_photo()
            timings["trigger_s"] = time.perf_counter() - t0
            new = [r for r in self.client.picture_list() if r.picture_id not in before]
            if not new:
                return CaptureResult(CaptureStatus.NO_NEW_PICTURE, CaptureStatus.NO_NEW_PICTURE.value)
            pid = new[-1].picture_id
            result = self._download_and_decode(pid, timings)
        except CameraTimeoutError as err:
            return CaptureResult(CaptureStatus.CAMERA_TIMEOUT, str(err), timings=timings)
        except CameraConnectionError as err:
            return CaptureResult(CaptureStatus.CAMERA_UNREACHABLE, str(err), timings=timings)
        except ProtocolError as err:
            return CaptureResult(CaptureStatus.PROTOCOL_ERROR, str(err), timings=timings)
        except (LfpFormatError, DecodeError) as err:  # the calibration file
            return CaptureResult(CaptureStatus.DECODE_FAILED, f"calibration: {err}", timings=timings)
        if not result.success:
            return result
        lf = result.light_field
        assert lf is not None
        pose = self._pose(trigger_ns, unstarted)
        failed = isinstance(pose, CaptureResult)
        self._write_sidecar(
            Path(result.lfp_path), pid, label, trigger_ns,
            pose_error=pose.reason if failed else "",
            T_world_cam=None if failed else pose[0], joint_positions=None if failed else pose[1],
        )  # fmt: skip
        if failed:
            pose.lfp_path, pose.lfp_bytes, pose.timings = result.lfp_path, result.lfp_bytes, timings
            return pose
        lf.T_world_cam = pose[0]
        lf.stamp_ns = trigger_ns
        lf.frame_id = self.frame_id
        lf.world_frame_id = self.world_frame_id
        lf.capture_id = pid
        lf.lfp_path = result.lfp_path
        lf.extra = {**lf.extra, "label": label}
        timings["total_s"] = time.perf_counter() - t0
        result.timings = timings
        return result

    def _download_and_decode(self, pid: str, timings: dict) -> CaptureResult:
        assert self.calibration is not None
        name = _SAFE.sub("_", pid)
        reason = ""
        for attempt in range(self.integrity_retries + 1):
            t = time.perf_counter()
            last = [0.0]

            def report(done: int, total: int, last: list[float] = last) -> None:
                if done == total or time.perf_counter() - last[0] > 0.5:
                    last[0] = time.perf_counter()
                    self.progress(f"downloading {pid}: {done / total:5.1%} of {total / 1e6:.1f} MB")

            data = self.client.download_picture(pid, progress=report)
            timings["download_s"] = time.perf_counter() - t
            timings["download_bytes"] = len(data)
            path = atomic_write(self.save_dir / f"{name}.lfp", data)
            try:
                t = time.perf_counter()
                lf, dec_t = self.calibration.decode(data, camera=self.camera, progress=self.progress)
                timings.update(dec_t)
                timings["decode_total_s"] = time.perf_counter() - t
                return CaptureResult(CaptureStatus.OK, "", lf, str(path), data)
            except LfpIntegrityError as err:
                bad = path.with_name(f"{name}.rejected-{attempt}.lfp")
                os.replace(path, bad)
                reason = f"{err}; kept as {bad}"
                _log.warning("capture %s failed its sha1 check (attempt %d): %s", pid, attempt + 1, err)
            except (LfpFormatError, DecodeError) as err:
                return CaptureResult(CaptureStatus.DECODE_FAILED, str(err), lfp_path=str(path), lfp_bytes=data)
        return CaptureResult(
            CaptureStatus.CORRUPT_FILE, f"{self.integrity_retries + 1} downloads failed the sha1 check: {reason}"
        )

    def _wait_for_joint_states(self, timings: dict) -> str:
        """Before the trigger: wait up to ``pose_wait_s`` until the joint-state buffer reaches back to the clock's
        now, so the trigger is not before its oldest sample (a driver just started, its subscription not yet
        matched, holds none). "" once it does, else what was missing (the camera is triggered all the same: the
        picture is kept on disk, its sidecar says why it has no pose)."""
        if self.stamper is None:
            return ""
        t = time.perf_counter()
        started = self.stamper.buffer.wait_for_start(self.clock, self.pose_wait_s)
        timings["joint_states_wait_s"] = time.perf_counter() - t
        if started:
            return ""
        return f"no joint state stamped before the trigger had arrived in pose_wait_s = {self.pose_wait_s:g} s"

    def _pose(self, trigger_ns: int, unstarted: str = "") -> tuple[np.ndarray, dict[str, float] | None] | CaptureResult:
        """(T_world_cam, the interpolated joint positions or None for a fixed pose), or why there is none."""
        if self.stamper is None:
            return self.fixed_T_world_cam, None
        self.stamper.buffer.wait_for_after(trigger_ns, self.pose_wait_s)
        res = self.stamper.pose_at(trigger_ns)
        if not res.success:
            reason = f"{res.reason}; {unstarted}" if unstarted else res.reason
            return CaptureResult(CaptureStatus.POSE_UNAVAILABLE, reason)
        assert res.T_world_cam is not None
        return res.T_world_cam, res.positions

    def _write_sidecar(
        self,
        lfp: Path,
        capture_id: str,
        label: str,
        trigger_ns: int,
        *,
        T_world_cam: np.ndarray | None,
        joint_positions: dict[str, float] | None,
        pose_error: str,
    ) -> Path:
        """``<id>.json`` beside the .lfp: what the light field message carries beyond the file's own bytes."""
        sidecar = {
            "format": CAPTURE_SIDECAR_FORMAT,
            "capture_id": capture_id,
            "label": label,
            "lfp": lfp.name,
            "calibration": "calibration.lfp",
            "trigger_stamp_ns": int(trigger_ns),
            "frame_id": self.frame_id,
            "world_frame_id": self.world_frame_id,
            "pose_source": "fixed" if self.stamper is None else "joint_states",
            "T_world_cam": None if T_world_cam is None else np.asarray(T_world_cam, dtype=float).tolist(),
            "joint_positions": None if joint_positions is None else {k: float(v) for k, v in joint_positions.items()},
            "pose_error": pose_error,
        }
        return atomic_write(lfp.with_suffix(".json"), json.dumps(sidecar, indent=2).encode())
