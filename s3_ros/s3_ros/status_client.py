"""status: what the running S3 graph holds: its nodes and its most recent requests.

    status --ros-args -p nodes:="[generator, selector]" -p health_file:=out/up/health.json

Nodes: each expected node (``nodes``) and whether the ROS graph shows it, with the pid, state
and restarts ``./s3 up`` last wrote to ``health_file`` (when given and present); nodes the
graph shows beyond those are listed too. Requests: the selector's latest status of each of
the ``max_requests`` most recently updated requests (``/s3/get_request_status`` with ``#k``).
Exits 0 when the selector answered, 1 when it did not within ``timeout`` s.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from s3_msgs.msg import RequestStatus
from s3_msgs.srv import GetRequestStatus

STATE_NAMES = {v: k for k, v in vars(RequestStatus).items()
               if k.isupper() and isinstance(v, int)}
DISCOVERY_S = 1.0  # at least this long for DDS discovery to fill the graph before listing it


def _health(path: str) -> dict[str, dict]:
    if not path or not Path(path).is_file():
        return {}
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return {n["name"]: n for n in doc.get("nodes", []) if isinstance(n, dict) and "name" in n}


class StatusClient(Node):
    def __init__(self) -> None:
        super().__init__("s3_status")
        self.expected = [n for n in self.declare_parameter("nodes", [""]).value if n]
        self.health_file = str(self.declare_parameter("health_file", "").value)
        self.max_requests = int(self.declare_parameter("max_requests", 20).value)
        self.timeout = float(self.declare_parameter("timeout", 5.0).value)
        self.client = self.create_client(GetRequestStatus, "/s3/get_request_status")

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self, timeout_sec=0.05)

    def call(self, request_id: str) -> GetRequestStatus.Response | None:
        future = self.client.call_async(GetRequestStatus.Request(request_id=request_id))
        end = time.monotonic() + self.timeout
        while not future.done() and time.monotonic() < end:
            rclpy.spin_once(self, timeout_sec=0.05)
        return future.result() if future.done() else None

    def discover(self) -> set[str]:
        """Names of the nodes in the graph, after waiting for every expected one to appear
        (discovery of a loaded graph can take seconds) or ``timeout`` s, at least
        ``DISCOVERY_S``."""
        self.spin_for(DISCOVERY_S)
        end = time.monotonic() + self.timeout
        while True:
            in_graph = {name for name, _ in self.get_node_names_and_namespaces()}
            in_graph.discard(self.get_name())
            if set(self.expected) <= in_graph or time.monotonic() >= end:
                return in_graph
            self.spin_for(0.1)

    def report(self) -> int:
        in_graph = self.discover()
        health = _health(self.health_file)
        print("nodes:")
        for name in self.expected + sorted(in_graph - set(self.expected)):
            h = health.get(name)
            seen = "in graph" if name in in_graph else "NOT in graph"
            extra = "" if name in self.expected else "  (not one of ./s3 up's)"
            if h:
                pid = h.get("pid") or "-"
                print(f"  {name:<12} {seen:<13} pid {pid:>7}  {h.get('state', '?'):<10} "
                      f"restarts {h.get('restarts', 0)}{extra}")
            else:
                print(f"  {name:<12} {seen}{extra}")
        if not self.client.wait_for_service(timeout_sec=self.timeout):
            print("requests: the selector does not answer /s3/get_request_status "
                  f"(waited {self.timeout:g} s); is the graph up (./s3 up)?")
            return 1
        print("requests (most recently updated first):")
        shown = 0
        for k in range(self.max_requests):
            reply = self.call(f"#{k}")
            if reply is None:
                print("  (the selector stopped answering)")
                return 1
            if not reply.found:
                break
            s = reply.status
            print(f"  {s.request_id:<16} {STATE_NAMES.get(s.state, s.state):<16} "
                  f"{s.node:<12} {s.message[:100]}")
            shown += 1
        if not shown:
            print("  none yet")
        return 0


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = StatusClient()
    try:
        return node.report()
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
