"""The fetch_bridge node in process (tier b): its physics thread stops without a traceback when the context is shut
down between the loop's check and a publish (Ctrl-C or SIGTERM while it steps)."""

import rclpy
from rclpy.parameter import Parameter

from glassloc_sim.nodes.fetch_bridge import FetchBridge


def test_physics_loop_ends_quietly_when_the_context_shuts_down_mid_step(ros_context):
    # Every physics step publishes /joint_states, so the first step after the shutdown publishes.
    node = FetchBridge(context=ros_context, parameter_overrides=[Parameter("joint_state_rate_hz", value=240.0)])
    try:
        node._running = False  # take the loop over from the node's own thread
        node._thread.join(timeout=5.0)
        assert not node._thread.is_alive()
        steps = []
        step = node.sim.step

        def step_then_shut_down(*args, **kwargs):
            step(*args, **kwargs)
            steps.append(1)
            if len(steps) == 3:
                rclpy.shutdown(context=ros_context)  # what the signal handler does, here mid-iteration

        node.sim.step = step_then_shut_down
        node._running = True
        node._physics_loop()  # returns: no RCLError from the publish after the shutdown
        assert len(steps) == 3  # it published after steps 1 and 2, then stopped at the failed publish
    finally:
        node._running = False
        node.sim.close()
