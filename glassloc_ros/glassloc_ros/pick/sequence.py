"""The GlassLoc pick sequence without ROS: viewpoints -> captures -> DLV -> ranked grasps -> execution.

The ``pick`` action of the arm executor runs :func:`run_pick` with its stage operations as callables (moves
in-process, capture/volume/detection as service calls); tests run it with plain functions. Expected failures
(a capture that fails, no grasp, every grasp refused) are :class:`PickResult` values with a :class:`PickError`
code and a message; a malformed goal raises :class:`PickGoalError` before anything moves.

Rules (docs/arm.md, "pick action"):

- viewpoints in the goal's order; every one must be reached and captured (the DLV of fewer viewpoints than asked
  for is not what the planner asked for): a failed move or capture ends the pick with CAPTURE_FAILED;
- the volume is built from exactly this goal's captures (passed to ``build_volume``), never from whatever else a
  builder may have buffered;
- up to ``max_attempts`` ranked grasps are tried best first; a *planning rejection* (the executor refused the grasp
  before the arm moved: unreachable / in collision) moves on to the next grasp, any other execution failure (the
  arm moved: gripper empty, timeout, aborted) stops;
- the cancel event is checked before every stage and after it, and handed to every stage so a running motion (or
  a wait on a service) can stop early; a pick whose cancel event is set ends CANCELED whatever the stage said;
- progress (0..1) never decreases: each viewpoint's move and capture, the build, the detection and the execution
  are equal steps, attempts share the execution step.
"""

from __future__ import annotations

import enum
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol


class PickError(enum.IntEnum):
    """Result codes; the values are ``glassloc_msgs/action/Pick`` Result constants."""

    NONE = 0
    CAPTURE_FAILED = 1
    VOLUME_FAILED = 2
    NO_GRASP = 3
    EXECUTION_FAILED = 4
    CANCELED = 5


class Stage(enum.Enum):
    """Feedback stages; the values are the action's ``feedback.stage`` strings."""

    MOVING_TO_VIEWPOINT = "moving_to_viewpoint"
    CAPTURING = "capturing"
    BUILDING_VOLUME = "building_volume"
    DETECTING = "detecting"
    EXECUTING = "executing"


class PickGoalError(ValueError):
    """A malformed goal (unknown viewpoint, bad attempt count, ...). ``code``: the stage's error code to report."""

    def __init__(self, message: str, code: PickError = PickError.CAPTURE_FAILED) -> None:
        super().__init__(message)
        self.code = code


@dataclass
class Outcome:
    """What a stage operation returns.

    ``value``: the capture (a light field), the volume, or the list of ranked grasps (best first);
    ``rejected``: for ``execute`` only, True when the grasp was refused while planning and the arm did not move;
    ``timings``: for ``capture`` only, optional stage seconds the camera driver reported (``camera_s``,
    ``download_s``, ``decode_s``; see :class:`PerceptionTimes`).
    """

    success: bool
    message: str = ""
    value: Any = None
    rejected: bool = False
    timings: dict[str, float] = field(default_factory=dict)


class StageOps(Protocol):
    """The operations a pick needs. Each receives the pick's cancel event and should return early when it is set."""

    def move_to_viewpoint(self, name: str, cancel: threading.Event) -> Outcome: ...

    def capture(self, label: str, cancel: threading.Event) -> Outcome: ...

    def build_volume(self, captures: Sequence[Any], cancel: threading.Event) -> Outcome: ...

    def detect(self, max_grasps: int, cancel: threading.Event) -> Outcome: ...

    def execute(self, grasp: Any, cancel: threading.Event) -> Outcome: ...


@dataclass(frozen=True)
class Feedback:
    """One feedback line: ``stage``, ``progress`` in [0, 1] (non-decreasing within a pick) and ``detail``.

    ``detail`` reads ``"<item>: started"`` when a stage begins and ``"<item>: ok: <message>"`` or
    ``"<item>: failed: <message>"`` when it ends; ``item`` is the viewpoint name, ``volume``, ``grasps`` or
    ``grasp <k>/<n>``. ``perception_s``: the perception's seconds so far (:class:`PerceptionTimes`).
    """

    stage: Stage
    progress: float
    detail: str
    perception_s: float = 0.0


@dataclass
class PerceptionTimes:
    """Wall seconds of a pick's perception.

    ``capture_s``: every capture's download and decode (the driver's own figures when the capture reports them,
    else the capture stage's wall time less ``camera_s``); ``camera_s``: the cameras' time from trigger to
    picture (exposure and processing; the emulator's rendering in simulation), kept apart because it is not
    computation of ours; ``volume_s``, ``detect_s``: the build and detection stages' wall times.
    """

    capture_s: float = 0.0
    camera_s: float = 0.0
    volume_s: float = 0.0
    detect_s: float = 0.0

    @property
    def perception_s(self) -> float:
        return self.capture_s + self.volume_s + self.detect_s

    def add_capture(self, wall_s: float, timings: dict[str, float]) -> None:
        camera = max(0.0, float(timings.get("camera_s", 0.0)))
        self.camera_s += camera
        if "download_s" in timings or "decode_s" in timings:
            self.capture_s += max(0.0, float(timings.get("download_s", 0.0))) + max(
                0.0, float(timings.get("decode_s", 0.0))
            )
        else:
            self.capture_s += max(0.0, wall_s - camera)


@dataclass
class PickResult:
    """The pick's outcome: ``error`` (NONE = placed), a message, the executed grasp (None unless the arm moved
    to execute one: a success, or a failure after the arm moved), how
    many grasps were tried, how many of them were refused while planning, whether the arm moved to execute one
    (``executed``) and the perception's seconds (``times``)."""

    error: PickError
    message: str
    grasp: Any = None
    attempts: int = 0
    refused: int = 0
    executed: bool = False
    times: PerceptionTimes = field(default_factory=PerceptionTimes)
    captures: list[Any] = field(default_factory=list)
    volume: Any = None
    grasps: list[Any] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.error is PickError.NONE


def validate_goal(
    viewpoints: Sequence[str], known: Sequence[str], default: Sequence[str], max_attempts: int
) -> tuple[list[str], int]:
    """The viewpoints to visit and the number of grasps to try, or :class:`PickGoalError`.

    Parameters
    ----------
    viewpoints : the goal's viewpoint names, in order, each at most once; empty = ``default``.
    known : every viewpoint name the executor has.
    default : the executor's default list.
    max_attempts : grasps to try; 0 means 1.
    """
    names = list(viewpoints) or list(default)
    if not all(isinstance(n, str) for n in names):
        raise PickGoalError(f"viewpoint names must be strings, got {names!r}")
    if not names:
        raise PickGoalError("no viewpoints: the goal names none and the executor has no default list")
    unknown = [n for n in names if n not in known]
    if unknown:
        raise PickGoalError(f"unknown viewpoint(s) {_listing(unknown)}; known: {', '.join(known)}")
    repeated = sorted(n for n, k in Counter(names).items() if k > 1)
    if repeated:  # a second capture from the same viewpoint adds nothing to the volume, and a long list never ends
        raise PickGoalError(f"viewpoint(s) {_listing(repeated)} named more than once: name each viewpoint once")
    if isinstance(max_attempts, bool) or not isinstance(max_attempts, int) or max_attempts < 0:
        raise PickGoalError(f"max_attempts must be an integer >= 0, got {max_attempts!r}", PickError.EXECUTION_FAILED)
    return names, max(1, max_attempts)


def _listing(names: Sequence[str], most: int = 5, width: int = 40) -> str:
    """``'a', 'b', ... (12 in all)``: at most ``most`` names, each cut to ``width`` characters."""
    shown = [repr(n if len(n) <= width else n[:width] + "...") for n in names[:most]]
    return ", ".join(shown) + (f", ... ({len(names)} in all)" if len(names) > most else "")


class _Progress:
    """Feedback with a progress value that can only grow."""

    def __init__(self, steps: int, callback: Callable[[Feedback], None] | None, times: PerceptionTimes) -> None:
        self.steps = steps
        self.done = 0.0
        self.callback = callback
        self.times = times

    def emit(self, stage: Stage, detail: str, *, step: float | None = None) -> None:
        if step is not None:
            self.done = max(self.done, min(float(step), self.steps))
        if self.callback is not None:
            self.callback(Feedback(stage, self.done / self.steps, detail, self.times.perception_s))


def run_pick(
    ops: StageOps,
    viewpoints: Sequence[str],
    *,
    max_attempts: int = 1,
    cancel: threading.Event | None = None,
    feedback: Callable[[Feedback], None] | None = None,
) -> PickResult:
    """Run one pick: every viewpoint (move, capture), the volume, the detection, then ranked grasps.

    Parameters
    ----------
    ops : the stage operations (:class:`StageOps`).
    viewpoints : names to visit in order, already validated (:func:`validate_goal`).
    max_attempts : how many ranked grasps to try at most (>= 1); ``detect`` is asked for this many.
    cancel : set by another thread to stop the pick; checked between stages and handed to each stage.
    feedback : called from this thread at the start and the end of every stage.

    Returns
    -------
    PickResult with ``error`` NONE on success, else the failing stage's code (or CANCELED) and a message that
    names the stage and repeats the stage's own message.
    """
    names = list(viewpoints)
    if not names:
        raise PickGoalError("no viewpoints to capture from")
    if isinstance(max_attempts, bool) or not isinstance(max_attempts, int) or max_attempts < 1:
        raise PickGoalError(f"max_attempts must be an integer >= 1, got {max_attempts!r}", PickError.EXECUTION_FAILED)
    cancel = cancel if cancel is not None else threading.Event()
    result = PickResult(PickError.NONE, "")
    progress = _Progress(2 * len(names) + 3, feedback, result.times)

    def canceled(where: str) -> PickResult:
        result.error, result.message = PickError.CANCELED, f"canceled {where}"
        return result

    times = result.times

    def stage(kind: Stage, item: str, call: Callable[[], Outcome], step: int) -> Outcome | None:
        """Run one stage with its feedback; None when the pick was canceled before or during it."""
        if cancel.is_set():
            return None
        progress.emit(kind, f"{item}: started")
        t0 = time.monotonic()
        out = call()
        if not isinstance(out, Outcome):
            raise TypeError(f"{kind.value} returned {type(out).__name__}, expected Outcome")
        wall = time.monotonic() - t0
        if kind is Stage.CAPTURING:
            times.add_capture(wall, out.timings)
        elif kind is Stage.BUILDING_VOLUME:
            times.volume_s += wall
        elif kind is Stage.DETECTING:
            times.detect_s += wall
        if cancel.is_set():
            progress.emit(kind, f"{item}: failed: canceled ({out.message})" if out.message else f"{item}: canceled")
            return None
        progress.emit(kind, f"{item}: {'ok' if out.success else 'failed'}: {out.message}", step=step)
        return out

    # Viewpoints: move, then capture; each must succeed.
    for i, name in enumerate(names):
        out = stage(Stage.MOVING_TO_VIEWPOINT, name, lambda n=name: ops.move_to_viewpoint(n, cancel), 2 * i + 1)
        if out is None:
            return canceled(f"while moving to viewpoint '{name}'")
        if not out.success:
            result.error = PickError.CAPTURE_FAILED
            result.message = f"moving to viewpoint '{name}' failed: {out.message}"
            return result
        out = stage(Stage.CAPTURING, name, lambda n=name: ops.capture(n, cancel), 2 * i + 2)
        if out is None:
            return canceled(f"while capturing at viewpoint '{name}'")
        if not out.success:
            result.error, result.message = PickError.CAPTURE_FAILED, f"capture at '{name}' failed: {out.message}"
            return result
        result.captures.append(out.value)

    step = 2 * len(names)
    captures = list(result.captures)
    out = stage(Stage.BUILDING_VOLUME, "volume", lambda: ops.build_volume(captures, cancel), step + 1)
    if out is None:
        return canceled("while building the volume")
    if not out.success:
        result.error, result.message = PickError.VOLUME_FAILED, f"building the volume failed: {out.message}"
        return result
    result.volume = out.value

    out = stage(Stage.DETECTING, "grasps", lambda: ops.detect(max_attempts, cancel), step + 2)
    if out is None:
        return canceled("while detecting grasps")
    ranked = list(out.value or []) if out.success else []
    if not out.success or not ranked:
        why = out.message if not out.success else f"the detector returned no grasp ({out.message})"
        result.error, result.message = PickError.NO_GRASP, f"grasp detection failed: {why}"
        return result
    result.grasps = ranked

    tries = ranked[:max_attempts]
    refusals: list[str] = []
    for k, grasp in enumerate(tries):
        result.attempts = k + 1
        item = f"grasp {k + 1}/{len(tries)}"
        done = step + 2 + (k + 1) / len(tries)
        out = stage(Stage.EXECUTING, item, lambda g=grasp: ops.execute(g, cancel), done)
        if out is None:
            return canceled(f"while executing grasp {k + 1}")
        if out.success:
            result.executed = True
            progress.emit(Stage.EXECUTING, f"{item}: done", step=progress.steps)
            result.grasp, result.message = grasp, f"grasp {k + 1} of {len(tries)} executed: {out.message}"
            return result
        if not out.rejected:  # the arm moved (or may have): trying another grasp blindly is not safe
            result.executed, result.grasp = True, grasp
            result.error = PickError.EXECUTION_FAILED
            result.message = f"executing grasp {k + 1} failed after the arm moved: {out.message}"
            return result
        refusals.append(f"#{k + 1}: {out.message}")
        result.refused += 1
    result.error = PickError.EXECUTION_FAILED
    result.message = f"the executor refused all {len(tries)} grasp(s) before moving ({'; '.join(refusals)})"
    return result
