"""``./s3 eval --graph``: the rollouts on the verifier pool of a running graph.

Generation and retargeting stay in this process; each reference goes to a verifier as a
VerifyReference goal (the pool's public interface: every verifier on the ROS domain serves
``/s3/verifiers/<id>/verify``, so verifier hosts started anywhere share a large run) with
``publish_trajectory`` set, for the achieved trajectory the cache keeps. A unit's references
are split over the verifiers found, each share sent as one lockstep batch; local worker
processes generate and retarget the next units meanwhile (``graph_units``). Nothing is
published on the graph's topics: the selector and the recorder never see the run.

A reference the message carries is what the in-process runner rolls out too
(``s3_eval.run.as_sent``), and rollouts are deterministic, so both give the same rows. The
executed timeline (stance blends, held past the end) is rebuilt here from the reference, as
the verifier builds it (``s3.stance_blend``).
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import rclpy
from rclpy.action import ActionClient
from rclpy.action.graph import get_action_names_and_types
from rclpy.executors import SingleThreadedExecutor
from s3_msgs.action import VerifyReference
from s3_msgs.msg import MotionCandidate

from s3.errors import S3Error
from s3.outcome import Outcome
from s3.robot_reference import RobotReference
from s3.stance_blend import ExecutedTimeline, held_to, with_stance_blends

from s3_ros.convert import outcome_from_message, reference_to_message
from s3_ros.verifier_actions import action_name, verifier_id_of

DISCOVERY_TIMEOUT_S = 30.0
"""s to wait for a first verifier on the domain."""
RESULT_TIMEOUT_S = 600.0
"""s a verifier may take for its share of one unit."""


@dataclass
class GraphResult:
    """A verifier's outcome in the shape ``s3_eval.run.run_unit`` reads (``verdict``: the
    outcome's verdict fields)."""

    verdict: Outcome
    timeline: ExecutedTimeline
    achieved_q: np.ndarray
    achieved_base_pos: np.ndarray
    achieved_base_quat: np.ndarray
    error: str = ""


class VerifierPool:
    """A client of every verifier of the ROS domain, spun on a thread of its own."""

    def __init__(self, policy: str) -> None:
        self.policy = policy
        self.owns_context = not rclpy.ok()
        if self.owns_context:
            rclpy.init()
        self.node = rclpy.create_node(f"s3_eval_{os.getpid()}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.clients: dict[str, ActionClient] = {}
        self.lock = threading.Lock()  # units in flight share the clients
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.executor.shutdown()
        for client in self.clients.values():
            client.destroy()
        self.node.destroy_node()
        if self.owns_context:
            rclpy.try_shutdown()

    def verifiers(self, timeout: float | None = None) -> list[str]:
        """The action names of the verifiers found, each with its server up (sorted); waits
        up to ``timeout`` (default ``DISCOVERY_TIMEOUT_S``) s for one."""
        timeout = DISCOVERY_TIMEOUT_S if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                names = sorted(n for n, _ in get_action_names_and_types(self.node)
                               if verifier_id_of(n) is not None)
                for name in names:
                    if name not in self.clients:
                        self.clients[name] = ActionClient(self.node, VerifyReference, name)
                ready = [n for n in names if self.clients[n].server_is_ready()]
            if ready:
                return ready
            if time.monotonic() > deadline:
                raise S3Error(f"no verifier on ROS domain {os.environ.get('ROS_DOMAIN_ID', '0')} "
                              f"after {timeout:g} s (looked for actions {action_name('<id>')}); start "
                              "the graph (./s3 up) or run without --graph")
            time.sleep(0.1)

    def rollouts(self, g1, refs: list[RobotReference]) -> list[GraphResult]:
        """One result per reference, from the pool (split over the verifiers found)."""
        names = self.verifiers()
        shares = np.array_split(np.arange(len(refs)), min(len(names), len(refs)))
        outcomes: list[Outcome | str | None] = [None] * len(refs)
        done = threading.Event()
        remaining = [len(refs)]
        lock = threading.Lock()

        def finish(i: int, value) -> None:
            outcomes[i] = value
            with lock:
                remaining[0] -= 1
                if remaining[0] == 0:
                    done.set()

        for name, share in zip(names, shares):
            for i in share:
                goal = VerifyReference.Goal(reference=_message(refs[i], int(i), len(refs)),
                                            publish_trajectory=True, batch_size=len(share))
                self._send(name, goal, lambda value, i=int(i): finish(i, value))
        if not done.wait(RESULT_TIMEOUT_S):
            raise S3Error(f"the verifier pool gave {len(refs) - remaining[0]} of {len(refs)} "
                          f"outcomes in {RESULT_TIMEOUT_S:g} s")
        return [self._result(g1, ref, o) for ref, o in zip(refs, outcomes)]

    def _send(self, name: str, goal, on_done) -> None:
        def accepted(future) -> None:
            handle = future.result()
            if handle is None or not handle.accepted:
                on_done(f"verifier {name} rejected the reference")
                return
            handle.get_result_async().add_done_callback(answered)

        def answered(future) -> None:
            result = future.result()
            if result is None or result.result is None:
                on_done(f"verifier {name} gave no result (status {getattr(result, 'status', '?')})")
            else:
                on_done(outcome_from_message(result.result.outcome))

        with self.lock:
            future = self.clients[name].send_goal_async(goal)
        future.add_done_callback(accepted)

    def _result(self, g1, ref: RobotReference, outcome: Outcome | str | None) -> GraphResult:
        empty = np.zeros((0, 29))
        timeline = with_stance_blends(ref, g1)
        if not isinstance(outcome, Outcome) or outcome.error:
            why = outcome.error if isinstance(outcome, Outcome) else str(outcome)
            return GraphResult(Outcome("", 0, ref.retargeter), timeline, empty, empty[:, :3],
                               empty[:, :4], error=why)
        if outcome.policy != self.policy:
            raise S3Error(f"the graph's verifiers roll out with policy {outcome.policy!r}, not "
                          f"{self.policy!r}: run with --policy {outcome.policy}, or start the "
                          f"verifiers with policy {self.policy}")
        if outcome.achieved_q is None:
            return GraphResult(outcome, timeline, empty, empty[:, :3], empty[:, :4],
                               error="the outcome carries no achieved trajectory")
        return GraphResult(outcome, held_to(timeline, outcome.achieved_q.shape[0]),
                           outcome.achieved_q, outcome.achieved_base_pos,
                           outcome.achieved_base_quat)


def _message(ref: RobotReference, index: int, count: int):
    cand = MotionCandidate(request_id=f"s3_eval_{os.getpid()}", candidate_index=index,
                           num_candidates=count, generator="s3_eval")
    return reference_to_message(ref, cand)


def graph_units(prepared_units: Iterable[list], finish_unit: Callable[[list, Callable], list],
                policy: str) -> Iterator[list]:
    """The samples of each prepared unit, its references rolled out under ``policy`` on the
    graph's verifier pool by ``finish_unit(pending, rollouts)``.

    ``prepared_units`` is lazy (the runner generates and retargets over its worker processes
    while earlier units are out on the pool): up to two units per verifier are in flight, so
    verifiers on other hosts are kept busy and local work overlaps remote rollouts.
    """
    from s3.g1_model import load_g1
    pool = VerifierPool(policy)
    try:
        in_flight = 2 * len(pool.verifiers())  # and fail before any generation without a graph
        g1 = load_g1()
        with ThreadPoolExecutor(max_workers=in_flight) as threads:
            futures: deque[Future] = deque()
            for pending in prepared_units:
                futures.append(threads.submit(
                    finish_unit, pending, lambda refs: pool.rollouts(g1, refs)))
                while len(futures) >= in_flight or (futures and futures[0].done()):
                    yield futures.popleft().result()
            while futures:
                yield futures.popleft().result()
    finally:
        pool.close()
