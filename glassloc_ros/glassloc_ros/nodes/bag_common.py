"""Helpers shared by the bag recorder and player nodes: rclpy <-> recorded QoS, message classes by name."""

from __future__ import annotations

import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from glassloc_ros.bag.store import BagError, QosSpec


def message_class(msgtype: str) -> type:
    """'pkg/msg/Name' -> the rclpy message class (the package must be built and on the path)."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as err:
        raise BagError(f"unknown message type '{msgtype}': not importable in this workspace ({err})") from err


def qos_to_spec(qos: QoSProfile) -> QosSpec:
    return QosSpec(
        reliability=int(qos.reliability.value),
        durability=int(qos.durability.value),
        history=int(qos.history.value),
        depth=max(1, int(qos.depth)),
    )


def spec_to_qos(spec: QosSpec) -> QoSProfile:
    reliability = ReliabilityPolicy(spec.reliability)
    durability = DurabilityPolicy(spec.durability)
    if reliability not in (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT):
        reliability = ReliabilityPolicy.RELIABLE
    if durability not in (DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL):
        durability = DurabilityPolicy.VOLATILE
    history = HistoryPolicy.KEEP_ALL if spec.history == HistoryPolicy.KEEP_ALL.value else HistoryPolicy.KEEP_LAST
    return QoSProfile(history=history, depth=spec.depth, reliability=reliability, durability=durability)
