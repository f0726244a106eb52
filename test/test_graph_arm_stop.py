"""Graph test: ``~/stop`` during a viewpoint move, fetch_bridge (pybullet) + arm_executor as processes (loopback).

The bridge publishes every physics step (240 Hz) and runs at half real time, slower than the executor's clock, as a
loaded machine makes it. The stop must slow every joint down from the speed it has when the stop arrives, never
reversing it (a stop planned from an older joint state starts where the arm was then, and the bridge's position
control pulls the arm back there at several rad/s), and the request must answer ABORTED with the arm at rest (an
answer after the stop's planned duration on the executor's clock comes while the slower bridge is still braking).
"""

import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from glassloc_msgs.msg import ArmState
from glassloc_msgs.srv import MoveToViewpoint
from glassloc_ros.arm import ARM_JOINTS

pytestmark = [pytest.mark.graph, pytest.mark.timeout(300)]

MOVE, STOP = "/arm_executor/move_to_viewpoint", "/arm_executor/stop"


def _arm_velocity(msg: JointState) -> np.ndarray:
    index = {n: i for i, n in enumerate(msg.name)}
    return np.array([msg.velocity[index[n]] for n in ARM_JOINTS])


def test_stop_brakes_from_the_arm_state_and_answers_at_rest(graph):
    graph.start("glassloc_sim", "fetch_bridge", params={"real_time_factor": 0.5, "joint_state_rate_hz": 240.0})
    graph.start("glassloc_ros", "arm_executor", params={"velocity_scale": 1.0})
    move = graph.wait_for_service(MOVE, MoveToViewpoint, timeout=60)
    graph.wait_for_service(STOP, Trigger, timeout=60)
    states: list[tuple[float, np.ndarray]] = []
    arm: list[ArmState] = []
    graph.node.create_subscription(
        JointState, "/joint_states", lambda m: states.append((time.monotonic(), _arm_velocity(m))), 500
    )
    graph.node.create_subscription(ArmState, "/arm_executor/state", arm.append, 10)
    assert graph.call(MoveToViewpoint, MOVE, MoveToViewpoint.Request(viewpoint_name="left"), timeout=120).success

    for speed in (0.3, 0.9):  # rad/s of the fastest joint when the stop is sent: accelerating, near full speed
        arm.clear()
        future = move.call_async(MoveToViewpoint.Request(viewpoint_name="right"))
        graph.spin_until(lambda: any(s.state == ArmState.MOVING for s in arm), 60, "the arm moving")
        graph.spin_until(lambda s=speed: np.max(np.abs(states[-1][1])) >= s, 30, f"a joint at {speed} rad/s")
        t_stop = time.monotonic()
        v_stop = states[-1][1]
        assert graph.call(Trigger, STOP, Trigger.Request(), timeout=30).success
        graph.spin_until(future.done, 30, "the move's answer")
        t_answer = time.monotonic()
        res = future.result()
        assert res.error_code == MoveToViewpoint.Response.ABORTED, res.message
        graph.spin_until(lambda t=t_answer: states[-1][0] > t + 1.0, 10, "a second of joint states")

        during = np.array([v for t, v in states if t_stop <= t <= t_answer + 1.0])
        moving = np.abs(v_stop) > 0.05
        reverse = -(np.sign(v_stop) * during)[:, moving]
        assert reverse.max() < 0.05, f"a joint pulled back at {reverse.max():.2f} rad/s after the stop"
        faster = (np.abs(during) - np.abs(v_stop)).max()
        assert faster < 0.1, f"a joint {faster:.2f} rad/s faster than when the stop was sent"
        after = [np.max(np.abs(v)) for t, v in states if t > t_answer][:3]
        assert max(after) < 0.05, f"answered ABORTED with a joint at {max(after):.3f} rad/s"
        assert graph.call(MoveToViewpoint, MOVE, MoveToViewpoint.Request(viewpoint_name="left"), timeout=120).success
