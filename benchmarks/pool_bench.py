"""Benchmark of the verifier pool: candidates per second with K = 1 and K = 2 verifier nodes.

Run: ./s3 bench pool
Starts the dispatcher and K verifiers (wbc policy) on a private ROS domain, publishes N = 8
references of a ~4 s clip ("a person walks forward", procedural backend, direction
retargeter, seeds 0..7; 4 s + 3 s blend-in + 2 s blend-out = 9 s simulated each) and times
from the first reference published to the last outcome received. Figures depend on what else
the machine runs; the script prints the load average beside them.
"""

from __future__ import annotations

import io
import os
import random
import time

N = 8
os.environ["ROS_DOMAIN_ID"] = str(random.randint(201, 230))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from s3_msgs.msg import MotionCandidate, RolloutOutcome  # noqa: E402
from s3_msgs.msg import RobotReference as RobotReferenceMsg  # noqa: E402

from s3.g1_model import load_g1  # noqa: E402
from s3.launcher import Launcher, NodeSpec  # noqa: E402
from s3.generation import make_backend  # noqa: E402
from s3.retarget.direction_matching import DirectionMatchingRetargeter  # noqa: E402
from s3_ros.convert import reference_to_message  # noqa: E402

QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def references(rid: str) -> list[RobotReferenceMsg]:
    g1 = load_g1()
    retarget = DirectionMatchingRetargeter(g1).retarget
    clips = make_backend("procedural").generate_batch("a person walks forward", list(range(N)))
    return [reference_to_message(retarget(c), MotionCandidate(
        request_id=rid, candidate_index=i, num_candidates=N, generator="procedural"))
        for i, c in enumerate(clips)]


def spin_until(node, predicate, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > end:
            raise TimeoutError("timed out")


def run(k: int, node, pub, outcomes: list) -> tuple[float, dict[str, int], float]:
    out = io.StringIO()
    specs = [NodeSpec(name="dispatcher", command=["dispatcher"], package="s3_verifier",
                      parameters={"max_batch": N, "heartbeat_timeout": 20.0})]
    specs += [NodeSpec(name=f"verifier_{i}", command=["verifier"], package="s3_verifier",
                       parameters={"policy": "wbc", "deployment_policy": "wbc"}, ready_timeout=120)
              for i in range(k)]
    launcher = Launcher(specs, out=out)
    try:
        assert launcher.start() is None, out.getvalue()
        spin_until(node, lambda: out.getvalue().count("joined the pool") >= k
                   and pub.get_subscription_count() >= 1, 60)
        rid = f"bench_k{k}"
        refs = references(rid)
        outcomes.clear()
        t0 = time.perf_counter()
        for msg in refs:
            pub.publish(msg)
        spin_until(node, lambda: len([o for o in outcomes if o.request_id == rid]) >= N, 600)
        wall = time.perf_counter() - t0
        mine = [o for o in outcomes if o.request_id == rid]
        per = {}
        for o in mine:
            per[o.verifier_id] = per.get(o.verifier_id, 0) + 1
        assert all(not o.error for o in mine), [o.error for o in mine if o.error]
        return wall, per, sum(o.compute_time for o in mine) / N
    finally:
        launcher.stop()


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("pool_bench")
    outcomes: list = []
    node.create_subscription(RolloutOutcome, "/s3/outcomes", outcomes.append, QOS)
    pub = node.create_publisher(RobotReferenceMsg, "/s3/references", QOS)
    results = {}
    for k in (1, 2):
        load = os.getloadavg()[0]
        wall, per, cpu = run(k, node, pub, outcomes)
        results[k] = wall
        print(f"K = {k}: {N} candidates (wbc, 9 s simulated each) in {wall:.1f} s wall = "
              f"{N / wall:.2f} candidates/s; {cpu:.2f} s CPU per candidate; per verifier "
              f"{per}; load average before {load:.1f} on {os.cpu_count()} cores", flush=True)
    print(f"scaling K = 2 over K = 1: {results[1] / results[2]:.2f}x")
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
