"""Camera pose at the trigger instant: joint states interpolated to the trigger time, FK, hand-eye extrinsics.

``T_world_cam = T_world_base @ fk(joint_names, q(t_trigger)) @ T_fk_cam`` where ``fk`` is the shared robot
model's forward kinematics (``glassloc_ros.arm.camera_pose`` returns the camera optical frame in base_link, so
``T_fk_cam`` is then the identity; give the hand-eye transform there if your FK ends at the flange).
Joint positions are interpolated linearly between the two samples that bracket the trigger time. A trigger
outside the buffered span, or a gap longer than ``max_gap_ns``, is a status, not a guess.
"""

from __future__ import annotations

import bisect
import enum
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

FK = Callable[[Sequence[str], Sequence[float]], np.ndarray]


class PoseStatus(enum.Enum):
    OK = "ok"
    NO_DATA = "no joint states received"
    TOO_EARLY = "trigger time is before the oldest buffered joint state"
    NOT_YET = "no joint state after the trigger time yet"
    GAP = "joint states around the trigger time are too far apart"
    MISSING_JOINT = "a joint needed by the kinematics is missing"
    FK_FAILED = "forward kinematics rejected the joint state"


@dataclass(frozen=True)
class PoseResult:
    status: PoseStatus
    T_world_cam: np.ndarray | None = None
    positions: dict[str, float] | None = None
    reason: str = ""

    @property
    def success(self) -> bool:
        return self.status is PoseStatus.OK


class JointStateBuffer:
    """A thread-safe, bounded, time-ordered buffer of joint states (as received from ``/joint_states``).

    It keeps the last ``keep_s`` seconds of stamps (and at most ``maxlen`` samples): a camera may take long
    between its trigger and the download (a slow exposure, the emulator rendering on a loaded CPU), and the pose
    at the trigger is interpolated only after that; a count-bound buffer at 50 Hz lost the trigger's samples
    within 40 s.
    """

    def __init__(self, maxlen: int = 200_000, *, keep_s: float = 600.0) -> None:
        self._t: deque[int] = deque(maxlen=maxlen)
        self._q: deque[dict[str, float]] = deque(maxlen=maxlen)
        self._keep_ns = int(keep_s * 1e9)
        self._lock = threading.Lock()
        self._new = threading.Condition(self._lock)
        # Arrival bookkeeping (monotonic clock), so a failure tells "no callbacks" from "old stamps".
        self._received = 0
        self._last_arrival: float | None = None

    def wait_for_after(self, stamp_ns: int, timeout_s: float) -> bool:
        """Block until a sample newer than ``stamp_ns`` arrived (True) or ``timeout_s`` passed (False)."""
        with self._new:
            return self._new.wait_for(lambda: bool(self._t) and self._t[-1] > stamp_ns, timeout=timeout_s)

    def wait_for_start(self, clock: Callable[[], int], timeout_s: float) -> bool:
        """Block until the oldest sample is stamped at or before ``clock()`` (True) or ``timeout_s`` passed (False).

        A trigger stamped with ``clock()`` after True is not before the buffer (TOO_EARLY). A subscription that has
        just started (a restarted driver, its publisher not yet matched) holds nothing, then only samples published
        after it matched; ``clock`` is polled too, so a sim-time clock that has not started yet (0) is waited for.
        """
        deadline = time.monotonic() + timeout_s
        with self._new:
            while not (self._t and self._t[0] <= clock()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._new.wait(min(left, 0.05))
            return True

    def add(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float]) -> None:
        """Add one sample; out-of-order or non-finite samples are dropped (they would break interpolation)."""
        usable = len(names) == len(positions) and bool(np.all(np.isfinite(positions)))
        arrival = time.monotonic()
        with self._lock:
            self._received += 1
            self._last_arrival = arrival
            if not usable:
                return
            if self._t and stamp_ns <= self._t[-1]:
                if stamp_ns == self._t[-1]:
                    self._q[-1] = {**self._q[-1], **dict(zip(names, map(float, positions), strict=True))}
                return
            prev = self._q[-1] if self._q else {}
            # Messages may carry a subset of joints (e.g. gripper separately): carry the others forward.
            self._t.append(int(stamp_ns))
            self._q.append({**prev, **dict(zip(names, map(float, positions), strict=True))})
            while self._t[0] < stamp_ns - self._keep_ns:
                self._t.popleft()
                self._q.popleft()
            self._new.notify_all()

    def __len__(self) -> int:
        return len(self._t)

    def latest_stamp(self) -> int | None:
        with self._lock:
            return self._t[-1] if self._t else None

    def describe_around(self, stamp_ns: int) -> str:
        """What the buffer holds relative to ``stamp_ns``: for failure reasons a person can act on."""
        with self._lock:
            received, last = self._received, self._last_arrival
            if not self._t:
                return f"buffer empty ({received} received)"
            ts = list(self._t)
        assert last is not None  # a buffered sample was received
        arrival = f"{received} received, the last {time.monotonic() - last:.3f} s ago"
        k = bisect.bisect_left(ts, stamp_ns)
        parts = [f"{len(ts)} samples from {(ts[0] - stamp_ns) * 1e-9:+.3f} s to {(ts[-1] - stamp_ns) * 1e-9:+.3f} s"]
        if 0 < k < len(ts):
            parts.append(f"bracketing gap {(ts[k] - ts[k - 1]) * 1e-9:.3f} s")
        if len(ts) > 1:
            parts.append(f"largest gap {max(np.diff(ts)) * 1e-9:.3f} s")
        return ", ".join(parts) + f" relative to the trigger; {arrival}"

    def interpolate(self, stamp_ns: int, *, max_gap_ns: int) -> tuple[PoseStatus, dict[str, float] | None]:
        with self._lock:
            if not self._t:
                return PoseStatus.NO_DATA, None
            ts = list(self._t)
            k = bisect.bisect_left(ts, stamp_ns)
            if k < len(ts) and ts[k] == stamp_ns:
                return PoseStatus.OK, dict(self._q[k])
            if k == 0:
                return PoseStatus.TOO_EARLY, None
            if k == len(ts):
                return PoseStatus.NOT_YET, None
            t0, t1 = ts[k - 1], ts[k]
            if t1 - t0 > max_gap_ns:
                return PoseStatus.GAP, None
            q0, q1 = self._q[k - 1], self._q[k]
        w = (stamp_ns - t0) / (t1 - t0)
        return PoseStatus.OK, {n: q0[n] + w * (q1[n] - q0[n]) for n in q1 if n in q0}


class PoseStamper:
    """Computes T_world_cam at a trigger time from a :class:`JointStateBuffer` and an FK callable.

    Parameters
    ----------
    fk : callable(joint_names, positions) -> (4, 4)
        Forward kinematics to the frame ``T_fk_cam`` is relative to (e.g. ``glassloc_ros.arm.camera_pose``).
    joint_names : sequence of str
        Joints the FK needs (all must be in the interpolated state).
    T_world_base, T_fk_cam : (4, 4), optional
        Base pose in the world frame and the camera relative to the FK's end frame (hand-eye); identity.
    max_gap_ns : int
        Largest allowed spacing of the two bracketing joint states.
    """

    def __init__(
        self,
        fk: FK,
        joint_names: Sequence[str],
        *,
        T_world_base: np.ndarray | None = None,
        T_fk_cam: np.ndarray | None = None,
        max_gap_ns: int = 200_000_000,
        buffer: JointStateBuffer | None = None,
    ) -> None:
        self.fk = fk
        self.joint_names = list(joint_names)
        self.T_world_base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, np.float64)
        self.T_fk_cam = np.eye(4) if T_fk_cam is None else np.asarray(T_fk_cam, np.float64)
        for name, T in (("T_world_base", self.T_world_base), ("T_fk_cam", self.T_fk_cam)):
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError(f"{name} must be a finite 4x4 matrix")
        self.max_gap_ns = int(max_gap_ns)
        self.buffer = buffer if buffer is not None else JointStateBuffer()
        self._fk_lock = threading.Lock()

    def pose_at(self, stamp_ns: int) -> PoseResult:
        status, q = self.buffer.interpolate(stamp_ns, max_gap_ns=self.max_gap_ns)
        if status is not PoseStatus.OK:
            detail = self.buffer.describe_around(stamp_ns)
            return PoseResult(status, reason=f"{status.value} (trigger at {stamp_ns} ns; {detail})")
        assert q is not None
        missing = [n for n in self.joint_names if n not in q]
        if missing:
            return PoseResult(PoseStatus.MISSING_JOINT, positions=q, reason=f"missing joints {missing}")
        positions = [q[n] for n in self.joint_names]
        try:
            with self._fk_lock:
                T = np.asarray(self.fk(self.joint_names, positions), np.float64)
        except ValueError as err:
            return PoseResult(PoseStatus.FK_FAILED, positions=q, reason=str(err))
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return PoseResult(PoseStatus.FK_FAILED, positions=q, reason=f"FK returned {T.shape} / non-finite")
        return PoseResult(PoseStatus.OK, self.T_world_base @ T @ self.T_fk_cam, q)
