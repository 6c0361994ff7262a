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


def wait_for(node: rclpy.node.Node, predicate: Callable[[], bool], timeout: float = 120.0,
             what: Callable[[], object] | None = None) -> None:
    """Spin ``node`` until ``predicate()`` holds; fail the test after ``timeout`` s, saying
    ``what()`` (what is still missing) when given."""
    deadline = time.monotonic() + timeout
    while not predicate():
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout} s"
                                 + ("" if what is None else f": {what()}"))


def warm_up_pipeline(node: rclpy.node.Node, prompt, statuses: list, timeout: float = 180.0,
                     resend_s: float = 10.0) -> None:
    """Send one-candidate prompts on ``prompt`` until one has a status from the generator and
    a terminal status from the selector in ``statuses`` (this client's /s3/status subscription).

    Every link from this client through generator, retargeter, dispatcher, verifier and
    selector and back is then matched. Our own matches say nothing of the links between the
    nodes, and a message sent before its link matches is lost: on a loaded host discovery
    takes seconds (a CI run once waited 240 s for requests published too early)."""
    from s3_msgs.msg import PromptRequest, RequestStatus

    ends = (RequestStatus.DONE, RequestStatus.FAILED, RequestStatus.CANCELLED)

    def warmed() -> bool:
        ids = {s.request_id for s in statuses if s.request_id.startswith("warm-up-")}
        return any(any(s.request_id == rid and s.node == "generator" for s in statuses)
                   and any(s.request_id == rid and s.node == "selector" and s.state in ends
                           for s in statuses) for rid in ids)

    deadline = time.monotonic() + timeout
    k = 0
    while not warmed():
        prompt.publish(PromptRequest(request_id=f"warm-up-{k}", text="a person waves",
                                     num_candidates=1))
        k += 1
        resend = min(time.monotonic() + resend_s, deadline)
        while not warmed() and time.monotonic() < resend:
            rclpy.spin_once(node, timeout_sec=0.05)
        assert warmed() or time.monotonic() < deadline, \
            f"no warm-up prompt of {k} came back ended by the selector in {timeout} s"


def prompt_client(node: rclpy.node.Node) -> tuple[object, list, list]:
    """Subscribe ``node`` to /s3/status and /s3/candidates and publish on /s3/prompt; returns
    (prompt publisher, statuses, candidates) once a generator is connected."""
    from s3_msgs.msg import MotionCandidate, PromptRequest, RequestStatus

    statuses: list = []
    candidates: list = []
    node.create_subscription(RequestStatus, "/s3/status", statuses.append, QOS)
    node.create_subscription(MotionCandidate, "/s3/candidates", candidates.append, QOS)
    pub = node.create_publisher(PromptRequest, "/s3/prompt", QOS)
    wait_for(node, lambda: pub.get_subscription_count() > 0
             and node.count_publishers("/s3/status") > 0, timeout=20)
    return pub, statuses, candidates


def set_parameters(node, target, **values):
    """Set ``values`` on node ``target`` through its parameter services, as another process
    would, one after the other in order; returns the SetParametersResult of each."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(node, target)
    assert client.wait_for_services(timeout_sec=10.0)
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    wait_for(node, future.done, timeout=10.0)
    return future.result().results
