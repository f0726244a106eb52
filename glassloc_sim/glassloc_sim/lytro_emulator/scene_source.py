"""The emulator's simulated scene: light fields rendered at the camera pose of the trigger instant.

In simulation the camera is where the Fetch bridge says the arm is: the emulator buffers the bridge's
``/joint_states`` (:class:`JointStatePose`, fed by :mod:`glassloc_sim.lytro_emulator.ros_joint_states` or by
hand in tests), computes ``T_world_cam = T_world_base @ glassloc_ros.arm.camera_pose(q(t_trigger))`` with the
joint state interpolated to the trigger time (the same :class:`glassloc_ros.lytro.PoseStamper` the driver
stamps with), and renders the scene there with :func:`glassloc_sim.render.render_lightfield`
(:class:`SceneSource`). ROS-free.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np

from glassloc_ros.geometry import yaw_transform
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lytro.lenslet import extended_camera
from glassloc_ros.lytro.pose import JointStateBuffer, PoseStamper
from glassloc_ros.world import load_world

_log = logging.getLogger("lytro_emulator")

#: base_link in the world (scene) frame, where the Fetch bridge places it: x, y, z (m), yaw (rad)
#: (config/world.yaml).
BRIDGE_BASE_XYZ_YAW = load_world().base_xyz_yaw


class SourceError(ValueError):
    """The source cannot produce a light field at this trigger (no camera pose, bad scene or camera)."""


def base_pose(xyz_yaw: Sequence[float]) -> np.ndarray:
    """[x, y, z, yaw] (m, rad) -> (4, 4) T_world_base (a base on the floor: rotation about z only)."""
    v = np.asarray(xyz_yaw, np.float64)
    if v.shape != (4,) or not np.all(np.isfinite(v)):
        raise SourceError(f"base pose must be 4 finite numbers [x, y, z, yaw], got {list(xyz_yaw)}")
    return yaw_transform(float(v[3]), v[:3])


class JointStatePose:
    """Camera pose at a trigger time from buffered joint states, FK and the base pose.

    Parameters
    ----------
    T_world_base : (4, 4)
        The robot base in the world (scene) frame; default: where the Fetch bridge puts it.
    fk : callable(names, positions) -> (4, 4), optional
        FK to the camera optical frame in base_link; default ``glassloc_ros.arm.camera_pose`` (hand-eye included).
    joints : sequence of str, optional
        Joints the FK needs; default ``glassloc_ros.arm.ARM_JOINTS``.
    time_mode : "trigger" or "latest"
        "trigger": interpolate to the trigger time, waiting up to ``wait_s`` for a sample after it (the
        joint-state stamps must share the emulator's wall clock). "latest": the newest sample, whatever its
        stamp (for a bridge on simulated time).
    """

    def __init__(
        self,
        T_world_base: np.ndarray | None = None,
        *,
        fk: Callable[[Sequence[str], Sequence[float]], np.ndarray] | None = None,
        joints: Sequence[str] | None = None,
        time_mode: str = "trigger",
        wait_s: float = 1.0,
        max_gap_s: float = 0.5,
    ) -> None:
        if time_mode not in ("trigger", "latest"):
            raise SourceError(f"time_mode must be 'trigger' or 'latest', got {time_mode!r}")
        if fk is None or joints is None:
            from glassloc_ros.arm import ARM_JOINTS, camera_pose

            fk = fk or camera_pose
            joints = joints or list(ARM_JOINTS)
        T = base_pose(BRIDGE_BASE_XYZ_YAW) if T_world_base is None else np.asarray(T_world_base, np.float64)
        gap = int(max_gap_s * 1e9)
        self.stamper = PoseStamper(fk, joints, T_world_base=T, max_gap_ns=gap, buffer=JointStateBuffer())
        self.time_mode = time_mode
        self.wait_s = wait_s

    @property
    def buffer(self) -> JointStateBuffer:
        return self.stamper.buffer

    def add(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float]) -> None:
        """One joint state (e.g. a sensor_msgs/JointState: header stamp in ns, name, position)."""
        self.stamper.buffer.add(stamp_ns, names, positions)

    def __call__(self, stamp_ns: int) -> np.ndarray:
        """(4, 4) T_world_cam at ``stamp_ns``; raises :class:`SourceError` when there is no pose to give."""
        if self.time_mode == "latest":
            latest = self.buffer.latest_stamp()
            if latest is None:
                raise SourceError("no joint states received")
            stamp_ns = latest
        else:
            self.buffer.wait_for_after(stamp_ns, self.wait_s)
        res = self.stamper.pose_at(stamp_ns)
        if not res.success:
            raise SourceError(f"no camera pose: {res.reason}")
        assert res.T_world_cam is not None
        return res.T_world_cam


class LiveObjects:
    """The simulated world's current object poses, so that every render shows the table as it is now.

    Fed with ``{key: T_world_obj}`` from the Fetch bridge's ``sim/object_poses`` (object keys such as
    ``wine_cup_1``: glassware name and scene id). This is the simulator rendering its own state, as a real camera
    sees the real table: nothing of it reaches perception except through the rendered pixels. Objects that fell
    below the table top by more than ``below_table_m`` are left out (they are on the floor, out of view).
    """

    def __init__(self, *, below_table_m: float = 0.10) -> None:
        import threading

        self._lock = threading.Lock()
        self._poses: dict[str, np.ndarray] | None = None
        self.below_table_m = float(below_table_m)
        self.updates = 0

    def update(self, poses: dict[str, np.ndarray]) -> None:
        with self._lock:
            self._poses = {str(k): np.asarray(T, np.float64).copy() for k, T in poses.items()}
            self.updates += 1

    def poses(self) -> dict[str, np.ndarray] | None:
        with self._lock:
            return None if self._poses is None else dict(self._poses)

    def apply(self, spec):
        """``spec`` with its objects replaced by the live ones (the spec itself when nothing was received)."""
        import dataclasses

        from glassloc_sim.bridge.pick import object_name
        from glassloc_sim.scenes.spec import ObjectSpec, Pose

        poses = self.poses()
        if poses is None:
            return spec
        objects = []
        for key, T in sorted(poses.items()):
            if T[2, 3] < -self.below_table_m:
                continue
            tail = key.rsplit("_", 1)[-1]
            objects.append(ObjectSpec(object_name(key), Pose.from_matrix(T), int(tail) if tail.isdigit() else 0))
        ids = [o.id for o in objects]
        if len(set(ids)) != len(ids) or 0 in ids:  # keys without unique ids: number them in key order
            for k, o in enumerate(objects):
                o.id = k + 1
        return dataclasses.replace(spec, objects=objects)


class SceneSource:
    """``source(stamp_ns) -> LightField``: the scene rendered at ``pose(stamp_ns)``, for :class:`LytroEmulator`.

    Parameters
    ----------
    spec : SceneSpec
        From :func:`glassloc_sim.scenes.load_scene`.
    camera : LightFieldCamera
        The kept sub-aperture camera the driver will decode (e.g. 7x7 of 320^2).
    pose : callable(stamp_ns) -> (4, 4)
        T_world_cam of the centre optical frame at the trigger (:class:`JointStatePose`, or a fixed pose).
    spp, seed : int
        Samples per pixel; render seed (each trigger uses ``seed + n`` for its n-th picture, so repeated
        captures carry independent noise, as a real sensor's would).
    render : "kept" or "extended"
        Render only the kept views (what the simulator renders; the lenslet model extrapolates the outer ring
        and margins) or all 9x9 decoded sub-apertures with margins (:func:`extended_camera`: exact forward
        model, 1.7x the rendering).
    live : LiveObjects, optional
        The simulated world's current object poses; when given (and fed), every render places the objects
        there instead of at the spec's poses.
    render_kwargs : dict
        Passed on to :func:`glassloc_sim.render.render_lightfield` (e.g. ``integrator``, ``exposure``).
    """

    def __init__(
        self,
        spec,
        camera: LightFieldCamera,
        pose: Callable[[int], np.ndarray],
        *,
        spp: int = 8,
        seed: int = 0,
        render: str = "kept",
        progress: Callable[[str], None] | None = None,
        live: LiveObjects | None = None,
        **render_kwargs,
    ) -> None:
        if render not in ("kept", "extended"):
            raise SourceError(f"render must be 'kept' or 'extended', got {render!r}")
        self.spec, self.camera, self.pose = spec, camera, pose
        self.spp, self.seed = int(spp), int(seed)
        self.render_camera = extended_camera(camera) if render == "extended" else camera
        self.progress = progress
        self.live = live
        self.render_kwargs = render_kwargs
        self.renders = 0
        #: (stamp_ns, T_world_cam) of every rendered trigger, for tests and logs.
        self.history: list[tuple[int, np.ndarray]] = []

    def __call__(self, stamp_ns: int) -> LightField:
        from glassloc_sim.render import RenderError, render_lightfield

        T = self.pose(stamp_ns)
        seed = self.seed + self.renders
        spec = self.live.apply(self.spec) if self.live is not None else self.spec
        _log.info("rendering %s (%d objects) at the trigger pose (spp %d, seed %d)", spec.name, len(spec.objects),
                  self.spp, seed)  # fmt: skip
        try:
            lf, _ = render_lightfield(
                spec, self.render_camera, T, spp=self.spp, seed=seed, ground_truth=False, stamp_ns=stamp_ns,
                progress=self.progress, **self.render_kwargs,
            )  # fmt: skip
        except RenderError as err:
            raise SourceError(f"render failed: {err}") from err
        self.renders += 1
        self.history.append((int(stamp_ns), np.asarray(T).copy()))
        return lf
