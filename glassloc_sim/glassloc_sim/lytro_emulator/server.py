"""Lytro camera emulator: a TCP server on loopback speaking the driver's protocol, with fault injection.

At every TAKE PHOTO the emulator asks its light-field source for the scene at the trigger instant
(``source(stamp_ns) -> LightField``; in simulation a renderer at the current camera pose), runs the lenslet
forward model and stores the .lfp, which the client then lists and downloads. Faults (:class:`FaultPlan`)
drop the connection mid-download, delay answers, or corrupt one chunk, a given number of times.

Only loopback addresses can be bound: the emulator never listens on a real network.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import hashlib
import logging
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lytro import protocol as p
from glassloc_ros.lytro.capture import encode_calibration, encode_capture
from glassloc_ros.lytro.errors import ProtocolError
from glassloc_ros.lytro.lenslet import LensletGeometry, extended_camera, white_image
from glassloc_sim.lytro_emulator.scene_source import BRIDGE_BASE_XYZ_YAW, SourceError

_log = logging.getLogger("lytro_emulator")
LOOPBACK = ("127.0.0.1", "::1", "localhost")
Source = Callable[[int], LightField]


@dataclass
class FaultPlan:
    """Faults to inject; each ``*_times`` counter is decremented when the fault fires (shared by connections)."""

    #: Close the connection once a picture download has served this many bytes (None: never).
    drop_after_bytes: int | None = None
    drop_times: int = 0
    #: Flip one byte in the n-th chunk (0-based) of a picture download.
    corrupt_chunk: int | None = None
    corrupt_times: int = 0
    #: Sleep before every answer (seconds).
    delay_s: float = 0.0
    #: Answer TAKE PHOTO without storing a picture.
    lose_picture_times: int = 0


class LytroEmulator:
    """The camera. Use as a context manager or call :meth:`start` / :meth:`stop`.

    Parameters
    ----------
    source : callable(stamp_ns) -> LightField
        The scene at the trigger instant (kept-size views or the :func:`extended_camera` views).
    geometry : LensletGeometry
        Sensor layout; must match the source's camera.
    host, port : str, int
        Loopback address; port 0 picks a free one (see :attr:`port`).
    chunk_limit : int
        Largest chunk served per READ (the real camera's buffer size is unknown; 64 KiB by default).
    """

    def __init__(
        self,
        source: Source,
        geometry: LensletGeometry,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        faults: FaultPlan | None = None,
        chunk_limit: int = 64 * 1024,
        noise_std: float = 0.0,
        clock: Callable[[], int] = time.time_ns,
        serial: str = "A000000000",
    ) -> None:
        if host not in LOOPBACK:
            raise ValueError(f"the emulator only binds loopback addresses {LOOPBACK}, not {host!r}")
        self.source, self.geometry = source, geometry
        self.faults = faults or FaultPlan()
        self.chunk_limit = chunk_limit
        self.noise_std = noise_std
        self.clock = clock
        self.info = p.CameraInfo("Lytro, Inc.", serial, "1.2.2", "emulator (glassloc_sim)")
        self._white = white_image(geometry)
        self._calibration = encode_calibration(geometry, white=self._white)
        self.pictures: dict[str, bytes] = {}
        self.records: list[p.PictureRecord] = []
        self.trigger_stamps: list[int] = []
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(1234)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._srv = socket.socket(family, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind((host, port))
        self.host, self.port = host, self._srv.getsockname()[1]
        self._threads: list[threading.Thread] = []
        self._conns: set[socket.socket] = set()
        self._stop = threading.Event()

    # ------------------------------------------------------------------------------------------ lifecycle
    def start(self) -> LytroEmulator:
        self._srv.listen(8)
        self._srv.settimeout(0.2)
        t = threading.Thread(target=self._accept_loop, name="lytro-emulator", daemon=True)
        t.start()
        self._threads.append(t)
        _log.info("Lytro emulator listening on %s:%d", self.host, self.port)
        return self

    def stop(self) -> None:
        self._stop.set()
        with self._lock:
            for c in list(self._conns):
                with contextlib.suppress(OSError):
                    c.shutdown(socket.SHUT_RDWR)
        for t in self._threads:
            t.join(timeout=5)
        self._srv.close()

    def __enter__(self) -> LytroEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            t = threading.Thread(target=self._serve, args=(conn,), name="lytro-conn", daemon=True)
            t.start()
            self._threads.append(t)

    # ------------------------------------------------------------------------------------------- protocol
    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(60.0)
        with self._lock:
            self._conns.add(conn)
        state = {"loaded": b"", "is_picture": False, "served": 0, "chunks": 0}

        def recv_exact(n: int) -> bytes:
            buf = bytearray()
            while len(buf) < n:
                part = conn.recv(n - len(buf))
                if not part:
                    raise ConnectionError("client closed")
                buf += part
            return bytes(buf)

        try:
            while not self._stop.is_set():
                msg = p.read_message(recv_exact, max_payload=p.MAX_COMMAND_PAYLOAD, expect_response=False)
                if self.faults.delay_s:
                    time.sleep(self.faults.delay_s)
                reply = self._handle(msg, state)
                if reply is None:  # injected drop
                    return
                conn.sendall(reply.encode())
        except (ConnectionError, TimeoutError, OSError):
            pass
        except ProtocolError as err:
            _log.warning("closing a connection after a malformed command: %s", err)
        finally:
            with self._lock:
                self._conns.discard(conn)
            conn.close()

    def _handle(self, msg: p.Message, state: dict) -> p.Message | None:
        C = p.CommandClass
        if msg.cls == C.CONTROL:
            if msg.command == p.Control.TAKE_PHOTO:
                self._take_photo()
            return p.response(msg)
        if msg.cls == C.LOAD:
            state.update(loaded=self._load(msg), is_picture=msg.command == p.Load.PICTURE, served=0, chunks=0)
            return p.response(msg)
        if msg.cls == C.QUERY:
            if msg.command == p.Query.CONTENT_LENGTH:
                return p.response(msg, struct.pack("<I", len(state["loaded"])))
            if msg.command == p.Query.BATTERY:
                return p.response(msg, struct.pack("<f", 87.5))
            now = datetime.datetime.now(datetime.UTC)
            ms = now.microsecond // 1000
            return p.response(
                msg, struct.pack("<7H", now.year, now.month, now.day, now.hour, now.minute, now.second, ms)
            )
        # READ CHUNK
        data: bytes = state["loaded"]
        off = msg.offset()
        if off > len(data):
            raise ProtocolError(f"read at offset {off} beyond the loaded {len(data)} bytes")
        chunk = data[off : off + min(msg.length, self.chunk_limit)]
        f = self.faults
        if state["is_picture"]:
            with self._lock:
                if (
                    f.drop_after_bytes is not None
                    and f.drop_times > 0
                    and state["served"] + len(chunk) > f.drop_after_bytes
                ):
                    f.drop_times -= 1
                    _log.info("fault: dropping the connection at %d bytes", state["served"])
                    return None
                if f.corrupt_chunk is not None and f.corrupt_times > 0 and state["chunks"] == f.corrupt_chunk and chunk:
                    f.corrupt_times -= 1
                    b = bytearray(chunk)
                    b[len(b) // 2] ^= 0xFF
                    chunk = bytes(b)
                    _log.info("fault: corrupted chunk %d", state["chunks"])
            state["served"] += len(chunk)
            state["chunks"] += 1
        return p.response(msg, chunk)

    def _load(self, msg: p.Message) -> bytes:
        L = p.Load
        if msg.command == L.CAMERA_INFO:
            return self.info.encode()
        if msg.command == L.PICTURE_LIST:
            with self._lock:
                return p.PictureList(list(self.records)).encode()
        if msg.command == L.CALIBRATION:
            return self._calibration
        if msg.command == L.PICTURE:
            pid, sub = p.parse_picture_load_payload(msg.payload)
            with self._lock:
                return self.pictures.get(pid, b"") if sub == "raw" else b""
        return b""  # FILE: no file system is emulated

    def _take_photo(self) -> None:
        stamp = int(self.clock())
        with self._lock:
            self.trigger_stamps.append(stamp)
            if self.faults.lose_picture_times > 0:
                self.faults.lose_picture_times -= 1
                return
            n = len(self.records) + 1
        try:
            lf = self.source(stamp)
        except SourceError as err:  # e.g. no camera pose yet: the shutter fires, no picture is stored
            _log.warning("no picture taken: %s", err)
            return
        data = encode_capture(lf, self.geometry, noise_std=self.noise_std, rng=self._rng, white=self._white)
        # Unique per picture (the same scene twice still gives two pictures).
        pid = "sha1-" + hashlib.sha1(data + struct.pack("<QI", stamp, n)).hexdigest()
        when = datetime.datetime.fromtimestamp(stamp / 1e9, datetime.UTC).strftime("%Y-%m-%dT%H:%M:%S.000Z")
        with self._lock:
            self.pictures[pid] = data
            self.records.append(p.PictureRecord(picture_id=pid, file=n, datetime_iso=when))
        _log.info("captured %s (%d bytes)", pid, len(data))


# ------------------------------------------------------------------------------------------------ entry point
def synthetic_source(camera: LightFieldCamera, *, depth_m: float) -> Source:
    """A textured plane at ``depth_m``, rendered analytically for the decoder's full view grid."""
    from glassloc_ros.lytro.synthetic import plane_lightfield

    ext = extended_camera(camera)
    cache: list[LightField] = []

    def source(stamp_ns: int) -> LightField:
        if not cache:
            cache.append(plane_lightfield(ext, depth_m=depth_m))
        lf = cache[0]
        return LightField(views=lf.views, camera=lf.camera, stamp_ns=stamp_ns, extra=lf.extra)

    return source


def file_source(path: str) -> Source:
    """Serve a stored light field (.npz written by LightField.save) at every trigger."""

    def source(stamp_ns: int) -> LightField:
        lf = LightField.load(path)
        lf.stamp_ns = stamp_ns
        return lf

    return source


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description="First-generation Lytro camera emulator (loopback only).")
    ap.add_argument("--config", help="YAML file with a lytro_emulator.ros__parameters section")
    ap.add_argument("--host", default="127.0.0.1", choices=LOOPBACK)
    ap.add_argument("--port", type=int, default=5678)
    ap.add_argument("--lightfield", help="serve this LightField .npz at every trigger (default: textured plane)")
    ap.add_argument("--scene", help="render this scene spec (YAML/JSON) at the camera pose of every trigger")
    ap.add_argument("--ros", action="store_true", help="with --scene: camera pose from /joint_states + FK")
    ap.add_argument("--joint-states-topic", default="/joint_states")
    ap.add_argument(
        "--objects-topic",
        default="sim/object_poses",
        help="with --ros: render the objects where the Fetch bridge says they are now ('' = at the spec's poses)",
    )
    ap.add_argument(
        "--pose-time",
        choices=("trigger", "latest"),
        default="trigger",
        help="joint state interpolated to the trigger time, or the newest (bridge on sim time)",
    )
    ap.add_argument(
        "--base-xyz-yaw",
        type=float,
        nargs=4,
        default=list(BRIDGE_BASE_XYZ_YAW),
        metavar=("X", "Y", "Z", "YAW"),
        help="base_link in the world (default: the Fetch bridge's)",
    )
    ap.add_argument(
        "--fixed-pose",
        type=float,
        nargs=7,
        default=None,
        metavar="V",
        help="with --scene and no --ros: T_world_cam as x y z qx qy qz qw",
    )
    ap.add_argument("--spp", type=int, default=8, help="samples per pixel of scene renders")
    ap.add_argument("--seed", type=int, default=0, help="render seed of the first picture (+1 per picture)")
    ap.add_argument("--grid", type=int, default=7, help="kept sub-apertures per axis of the synthetic/scene camera")
    ap.add_argument(
        "--render",
        choices=("kept", "extended"),
        default="kept",
        help="render the kept views (outer ring extrapolated) or all decoded sub-apertures",
    )
    ap.add_argument("--width", type=int, default=320, help="kept view size of the synthetic/scene camera (px)")
    ap.add_argument("--depth", type=float, default=0.45, help="synthetic plane depth (m)")
    ap.add_argument("--noise-std", type=float, default=0.0)
    ap.add_argument("--chunk-limit", type=int, default=64 * 1024)
    ap.add_argument("--drop-after-bytes", type=int, default=None)
    ap.add_argument("--drop-times", type=int, default=0)
    ap.add_argument("--corrupt-chunk", type=int, default=None)
    ap.add_argument("--corrupt-times", type=int, default=0)
    ap.add_argument("--delay", type=float, default=0.0)
    ap.add_argument("--ros-args", nargs=argparse.REMAINDER, help="ignored (accepted so ros2 run works)")
    return ap  # fmt: skip


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command line, with ``--config`` values filling every option left at its default.

    The YAML keys are the option names with underscores (``chunk_limit``); -1 means "never" for
    ``drop_after_bytes`` and ``corrupt_chunk``; an unknown key is an error (a typo would be ignored otherwise).
    """
    ap = _parser()
    args = ap.parse_args(argv)
    if args.config:
        import yaml

        try:
            with open(args.config) as f:
                doc = yaml.safe_load(f) or {}
        except (OSError, yaml.YAMLError) as err:
            ap.error(f"cannot read --config {args.config}: {err}")
        section = doc.get("lytro_emulator") if isinstance(doc, dict) else None
        conf = section.get("ros__parameters") if isinstance(section, dict) else None
        if not isinstance(conf, dict):
            ap.error(f"--config {args.config} has no lytro_emulator.ros__parameters mapping")
        unknown = sorted(set(conf) - set(vars(args)) | ({"config", "ros_args"} & set(conf)))
        if unknown:
            ap.error(f"--config {args.config}: unknown keys {unknown}")
        for key, value in conf.items():
            if key in ("drop_after_bytes", "corrupt_chunk") and value is not None and value < 0:
                value = None
            if key in ("scene", "lightfield", "fixed_pose") and value in ("", []):
                value = None
            if getattr(args, key) == ap.get_default(key):
                setattr(args, key, value)
    if args.ros and not args.scene:
        ap.error("--ros needs --scene (the camera pose only matters when a scene is rendered)")
    if args.scene and args.lightfield:
        ap.error("give --scene or --lightfield, not both")
    return args


def build(args: argparse.Namespace) -> tuple[LytroEmulator, Callable[[], None]]:
    """The emulator the options describe (not started) and a function that releases what it holds."""
    close: Callable[[], None] = lambda: None  # noqa: E731
    cam = LightFieldCamera.scaled(args.width, args.grid)
    if args.lightfield:
        cam = LightField.load(args.lightfield).camera
        source = file_source(args.lightfield)
    elif args.scene:
        from glassloc_sim.lytro_emulator.scene_source import JointStatePose, LiveObjects, SceneSource, base_pose
        from glassloc_sim.scenes import load_scene

        spec = load_scene(args.scene)
        live = None
        if args.ros:
            pose = JointStatePose(base_pose(args.base_xyz_yaw), time_mode=args.pose_time)
            from glassloc_sim.lytro_emulator.ros_joint_states import JointStateListener

            live = LiveObjects() if args.objects_topic else None
            close = JointStateListener(
                pose, topic=args.joint_states_topic, live=live, objects_topic=args.objects_topic
            ).close
        elif args.fixed_pose is not None:
            from scipy.spatial.transform import Rotation

            T = np.eye(4)
            T[:3, :3] = Rotation.from_quat(args.fixed_pose[3:]).as_matrix()
            T[:3, 3] = args.fixed_pose[:3]
            pose = lambda _stamp: T  # noqa: E731
        else:
            raise SourceError("--scene needs a camera pose: --ros (joint states) or --fixed-pose")
        source = SceneSource(spec, cam, pose, spp=args.spp, seed=args.seed, render=args.render, live=live)
    else:
        source = synthetic_source(cam, depth_m=args.depth)
    faults = FaultPlan(args.drop_after_bytes, args.drop_times, args.corrupt_chunk, args.corrupt_times, args.delay)
    emu = LytroEmulator(
        source, LensletGeometry.for_camera(cam), host=args.host, port=args.port, faults=faults,
        chunk_limit=args.chunk_limit, noise_std=args.noise_std,
    )  # fmt: skip
    return emu, close


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[lytro_emulator] %(message)s")
    try:
        emu, close = build(args)
    except (SourceError, ValueError, OSError) as err:
        print(f"lytro_emulator: {err}", file=sys.stderr)
        return 2
    emu.start()
    print(f"LYTRO_EMULATOR_PORT={emu.port}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
        close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
