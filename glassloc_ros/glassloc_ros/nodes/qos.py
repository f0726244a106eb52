"""Every QoS profile of the GlassLoc graph, defined once; publishers and subscribers of a topic use the same one.

Subscriptions that only size their own queue (``create_subscription(..., 50)``) keep a plain depth; the bag nodes
build profiles from what a bag or a publisher offers (:mod:`glassloc_ros.nodes.bag_common`).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

#: The last answer kept for late joiners, delivered reliably: volumes, grasps and their markers.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: ``dlv_builder``'s volume topic and its images (and ``grasp_detector``'s volume subscription): latched.
VOLUME_QOS = LATCHED_QOS

#: Light fields are large: the last few are kept for late joiners (a recorder, the DLV builder), reliably.
LIGHT_FIELD_QOS = QoSProfile(
    depth=4, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)

#: Reliable, volatile, the last 10: commands, joint states, the clock, object poses, the arm state, and a bag
#: topic whose recording has no QoS.
STREAM_QOS = QoSProfile(depth=10)

#: The ``pick`` action's feedback, on the server and on every client: a burst of fast stages must not drop lines.
FEEDBACK_QOS = QoSProfile(depth=100)
