"""The console's requests before the selector is discovered: one handed over while no
/s3/execute server is known waits (the page's thread never blocks) and is sent when the server
appears; one that waits longer than SELECTOR_WAIT_S is refused naming why. Both in this
process: a console node and, later, a stand-in action server."""

import itertools
import os
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.action import ActionServer  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from s3_msgs.action import ExecutePrompt  # noqa: E402

from s3.console_queue import ConsoleQueue  # noqa: E402
from s3_ros import console_node  # noqa: E402


DOMAINS = itertools.count(150 + os.getpid() % 50)
"""A DDS domain of its own for each test: no selector of another test (or of this file's
first test, still in the discovery cache) may answer."""


@pytest.fixture
def ros():
    rclpy.init(domain_id=next(DOMAINS))
    executor = SingleThreadedExecutor()
    yield executor
    executor.shutdown()
    rclpy.shutdown()


def spin_until(executor, predicate, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        executor.spin_once(timeout_sec=0.05)
        assert time.monotonic() < deadline, "timed out"


def test_a_request_waits_for_the_selector_and_is_sent_when_it_appears(ros):
    queue = ConsoleQueue()
    console = console_node.ConsoleNode(queue)
    ros.add_node(console)
    view = queue.submit("a person waves", 1)
    started = time.monotonic()
    console.send(view)
    assert time.monotonic() - started < 0.5  # handed over, not waited for
    spin_until(ros, lambda: time.monotonic() - started > 1.0, 5)
    assert queue.requests[view.request_id].state == "sent"  # still waiting, not refused

    goals = []

    def execute(handle):
        goals.append(handle.request.request.request_id)
        handle.succeed()
        return ExecutePrompt.Result(state=0, message="stand-in")

    server_node = rclpy.create_node("stand_in_selector")
    ActionServer(server_node, ExecutePrompt, "/s3/execute", execute)
    ros.add_node(server_node)
    spin_until(ros, lambda: goals, 30)
    assert goals == [view.request_id]
    spin_until(ros, lambda: queue.requests[view.request_id].finished, 10)
    assert queue.requests[view.request_id].message == "stand-in"
    server_node.destroy_node()
    console.destroy_node()


def test_a_request_is_refused_when_no_selector_appears(ros, monkeypatch):
    monkeypatch.setattr(console_node, "SELECTOR_WAIT_S", 0.5)
    queue = ConsoleQueue()
    console = console_node.ConsoleNode(queue)
    ros.add_node(console)
    view = queue.submit("a person waves", 1)
    console.send(view)
    spin_until(ros, lambda: queue.requests[view.request_id].finished, 10)
    got = queue.requests[view.request_id]
    assert got.state == "refused"
    assert "no selector serves /s3/execute after 0.5 s" in got.message
    console.destroy_node()
