"""Helpers for tests that start nodes with the launcher and talk to them over DDS."""

from __future__ import annotations

import io
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from s3.launcher import Launcher, NodeSpec

QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


@contextmanager
def running(specs: list[NodeSpec], client_name: str) -> Iterator[tuple[rclpy.node.Node, io.StringIO]]:
    """Start ``specs`` (each waited for), then a client node in this process; stop all after."""
    out = io.StringIO()
    launcher = Launcher(specs, out=out)
    assert launcher.start() is None, out.getvalue()
    rclpy.init()
    node = rclpy.create_node(client_name)
    try:
        yield node, out
    finally:
        node.destroy_node()
        rclpy.shutdown()
        launcher.stop()


def wait_for(node: rclpy.node.Node, predicate: Callable[[], bool], timeout: float = 120.0) -> None:
    """Spin ``node`` until ``predicate()`` holds; fail the test after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        rclpy.spin_once(node, timeout_sec=0.05)
        assert time.monotonic() < deadline, "timed out"
