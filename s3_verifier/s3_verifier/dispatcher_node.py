"""dispatcher: spreads the references of every request over the verifier pool.

Subscribes ``/s3/references``; publishes ``/s3/outcomes`` (each reference's outcome exactly
once per (request_id, candidate_index, retargeter)) and ``/s3/status``. Run one per graph.

Verifiers are found in the ROS graph by their action names ``/s3/verifiers/<id>/verify``
(s3_msgs/action/VerifyReference), looked up every ``discovery_period`` s: a verifier started
on any host of the ROS domain joins without configuration. References go out in order of
arrival (``s3_verifier.dispatch``: a later request never overtakes an earlier one; each free
verifier takes up to ceil(pending / alive) references of the oldest request, at most
``max_batch``, sent together as one lockstep batch). The least recently used free verifier
is served first.

A verifier's goals are given to another verifier when its action leaves the graph, when it
aborts or rejects them, when it sends no feedback for ``heartbeat_timeout`` s (a SIGKILLed
process stays in the DDS graph until its lease ends; the heartbeat tells sooner), or when no
result came within ``result_timeout`` s. A verifier that went silent is not used again until
it is heard from or ``suspect_retry`` s passed. A late result of a re-dispatched reference is
dropped if the reference's outcome was published already.

With no verifier usable, references wait: after ``waiting_status_after`` s each waiting
request gets a VERIFYING status saying so, and a reference that waited ``no_verifier_timeout``
s with none gets an outcome with ``error`` (and CANDIDATE_FAILED) naming the reason.

A reference outside the bounds of ``s3.bounds`` (not 50 Hz, longer than ``max_duration_s``,
base positions not finite, not grounded or travelling faster than a sprinter) is not
dispatched: its outcome is published at once with ``error`` naming the bound (and a
CANDIDATE_FAILED), so one message cannot hold the pool.

Parameters: ``max_batch`` (8), ``gather_window`` (0.3 s), ``discovery_period`` (0.5 s),
``heartbeat_timeout`` (5 s), ``result_timeout`` (600 s), ``suspect_retry`` (30 s),
``waiting_status_after`` (2 s), ``no_verifier_timeout`` (300 s), ``publish_trajectory``,
``max_duration_s`` (60 s, the ceiling: ``s3.bounds.MAX_DURATION_S``). All but
``discovery_period`` (a timer's period) can be set while the node runs; setting it, or a value
out of range, is refused with the reason and nothing changes.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.action.graph import get_action_names_and_types
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from s3_msgs.action import VerifyReference
from s3_msgs.msg import RequestStatus, RolloutOutcome
from s3_msgs.msg import RobotReference as RobotReferenceMsg

from s3 import bounds
from s3.errors import S3Error
from s3.outcome import Outcome

from s3_ros.convert import outcome_to_message, reference_from_message
from s3_ros.node_runner import RELIABLE, publish_status, run_node
from s3_ros.verifier_actions import ACTION_TYPE, action_name, verifier_id_of
from s3_verifier.dispatch import DispatchQueue, Key, Work

LIVE_PARAMETERS = ("max_batch", "gather_window", "heartbeat_timeout", "result_timeout",
                   "suspect_retry", "waiting_status_after", "no_verifier_timeout",
                   "publish_trajectory", "max_duration_s")
"""Parameters that can change while the node runs (node attributes of the same name, or the
dispatch queue's max_batch / gather_window)."""
POSITIVE = ("heartbeat_timeout", "result_timeout", "no_verifier_timeout")


def live_parameter_problem(name: str, value) -> str:
    """'' if ``value`` is acceptable for parameter ``name``, else why not."""
    if name == "max_batch" and int(value) < 1:
        return f"max_batch {value} must be at least 1"
    if name in POSITIVE and float(value) <= 0:
        return f"{name} {value} s must be positive"
    if name in ("gather_window", "suspect_retry", "waiting_status_after") and float(value) < 0:
        return f"{name} {value} s must not be negative"
    if name == "max_duration_s" and not 0.0 < float(value) <= bounds.MAX_DURATION_S:
        return (f"max_duration_s {value} is outside (0, {bounds.MAX_DURATION_S:g}] s "
                "(s3.bounds.MAX_DURATION_S is the ceiling)")
    return ""


@dataclass
class Sent:
    """One goal in flight."""

    work: Work
    verifier: str
    sent: float                 # [s] monotonic
    heard: float                # [s] last goal response or feedback
    handle: object = None       # ClientGoalHandle once accepted


@dataclass
class Verifier:
    """A verifier the graph shows."""

    name: str
    client: ActionClient
    in_flight: dict[int, Sent] = field(default_factory=dict)
    last_assigned: float = 0.0
    suspect_since: float | None = None   # went silent; not used until heard from or retried
    batches: int = 0
    announced: bool = False              # "joined the pool" was logged


class DispatcherNode(Node):
    def __init__(self) -> None:
        super().__init__("dispatcher")
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("max_batch", 8), ("gather_window", 0.3), ("discovery_period", 0.5),
            ("heartbeat_timeout", 5.0), ("result_timeout", 600.0), ("suspect_retry", 30.0),
            ("waiting_status_after", 2.0), ("no_verifier_timeout", 300.0),
            ("publish_trajectory", False), ("max_duration_s", bounds.MAX_DURATION_S))}
        if float(p["discovery_period"]) <= 0:
            raise S3Error("discovery_period must be positive")
        for name, value in p.items():
            problem = live_parameter_problem(name, value)
            if problem:
                raise S3Error(problem)
        self.max_duration_s = float(p["max_duration_s"])
        self.queue = DispatchQueue(int(p["max_batch"]), float(p["gather_window"]))
        self.heartbeat_timeout = float(p["heartbeat_timeout"])
        self.result_timeout = float(p["result_timeout"])
        self.suspect_retry = float(p["suspect_retry"])
        self.waiting_status_after = float(p["waiting_status_after"])
        self.no_verifier_timeout = float(p["no_verifier_timeout"])
        self.publish_trajectory = bool(p["publish_trajectory"])
        self.verifiers: dict[str, Verifier] = {}
        self.no_verifier_since: float | None = time.monotonic()
        self._token = 0
        self.out_pub = self.create_publisher(RolloutOutcome, "/s3/outcomes", RELIABLE)
        self.status_pub = self.create_publisher(RequestStatus, "/s3/status", RELIABLE)
        self.create_subscription(RobotReferenceMsg, "/s3/references", self.on_reference, RELIABLE)
        self.create_timer(float(p["discovery_period"]), self.discover)
        self.create_timer(0.1, self.tick)
        self.discover()
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.get_logger().info("dispatcher ready: verifiers are /s3/verifiers/<id>/verify")

    def on_set_parameters(self, params) -> SetParametersResult:
        """Apply every parameter but ``discovery_period`` live; refuse it and bad values."""
        for p in params:
            if p.name == "discovery_period":
                return SetParametersResult(successful=False, reason=(
                    "discovery_period cannot change while the dispatcher runs (the discovery "
                    "timer is created once); restart the node with the new value"))
            problem = live_parameter_problem(p.name, p.value)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        for p in params:
            if p.name == "max_batch":
                self.queue.max_batch = int(p.value)
            elif p.name == "gather_window":
                self.queue.gather_window = float(p.value)
            elif p.name in LIVE_PARAMETERS:
                setattr(self, p.name, type(getattr(self, p.name))(p.value))
            self.get_logger().info(f"{p.name} is now {p.value}")
        return SetParametersResult(successful=True)

    # --- the pool ----------------------------------------------------------------------
    def discover(self) -> None:
        # The graph lists an action while anyone uses it, our own clients included: a server
        # is what publishes the action's status topic.
        names = {verifier_id for name, types in get_action_names_and_types(self)
                 if ACTION_TYPE in types and (verifier_id := verifier_id_of(name))
                 and self.count_publishers(f"{name}/_action/status") > 0}
        for name in sorted(names - set(self.verifiers)):
            client = ActionClient(self, VerifyReference, action_name(name))
            self.verifiers[name] = Verifier(name, client)
        for name in sorted(set(self.verifiers) - names):
            v = self.verifiers.pop(name)
            self.lose(v, "its action left the graph")
            v.client.destroy()
            self.get_logger().warning(f"verifier {name} left the pool")

    def usable(self, now: float) -> list[Verifier]:
        out = []
        for v in self.verifiers.values():
            if v.suspect_since is not None and now - v.suspect_since < self.suspect_retry:
                continue
            if v.client.server_is_ready():
                if not v.announced:
                    v.announced = True
                    self.get_logger().info(f"verifier {v.name} joined the pool")
                out.append(v)
        return out

    def lose(self, v: Verifier, why: str, suspect: bool = False) -> None:
        """Give ``v``'s goals to others (their late results are dropped if redone)."""
        if suspect:
            v.suspect_since = time.monotonic()
        for sent in v.in_flight.values():
            self.queue.requeue(sent.work)
            rid, index, retargeter = sent.work.key
            if not self.is_published(sent.work.key):
                self.status(rid, RequestStatus.VERIFYING,
                            f"verifier {v.name} lost ({why}): {retargeter} reference of "
                            f"candidate {index} goes to another verifier", index)
        v.in_flight.clear()

    def is_published(self, key: Key) -> bool:
        req = self.queue.requests.get(key[0])
        return req is None or key in req.published

    # --- references in, goals out ------------------------------------------------------
    def on_reference(self, msg: RobotReferenceMsg) -> None:
        key = (msg.request_id, int(msg.candidate_index), msg.retargeter)
        expected = int(msg.num_candidates) * max(int(msg.num_retargeters), 1)
        why = self.queue.add(key, msg, expected, time.monotonic())
        if why:
            self.get_logger().warning(why)
            return
        problem = self.out_of_bounds(msg)
        if problem:
            self.get_logger().warning(f"reference {key} refused: {problem}")
            self.publish(Work(key, 0, time.monotonic(), msg), self.error_outcome(msg, problem))
            return
        self.tick()

    def out_of_bounds(self, msg: RobotReferenceMsg) -> str:
        """'' if the reference is within ``s3.bounds``, else the reason (its outcome's error)."""
        try:
            bounds.check_reference_header(msg.fps, int(msg.num_frames), self.max_duration_s)
            ref = reference_from_message(msg)
            bounds.check_reference_coordinates(ref.base_pos, ref.fps)
        except (ValueError, S3Error) as exc:
            return f"bad reference: {exc}"
        return ""

    def error_outcome(self, msg: RobotReferenceMsg, error: str) -> RolloutOutcome:
        o = Outcome(request_id=msg.request_id, candidate_index=msg.candidate_index,
                    retargeter=msg.retargeter, verifier_id=self.get_name(), policy="",
                    error=error, policy_is_deployment=False, num_candidates=msg.num_candidates,
                    num_retargeters=msg.num_retargeters)
        out = outcome_to_message(o)
        out.header.stamp = self.get_clock().now().to_msg()
        return out

    def tick(self) -> None:
        now = time.monotonic()
        self.check_in_flight(now)
        alive = self.usable(now)
        if alive:
            self.no_verifier_since = None
        elif self.no_verifier_since is None:
            self.no_verifier_since = now
        if not alive:
            self.wait_without_verifiers(now)
            return
        free = sorted((v for v in alive if not v.in_flight), key=lambda v: v.last_assigned)
        if not free:
            return
        for name, works in self.queue.plan([v.name for v in free], len(alive), now):
            self.send(self.verifiers[name], works, now)

    def send(self, v: Verifier, works: list[Work], now: float) -> None:
        v.last_assigned, v.batches = now, v.batches + 1
        for work in works:
            self._token += 1
            token = self._token
            sent = Sent(work, v.name, now, now)
            v.in_flight[token] = sent
            goal = VerifyReference.Goal(reference=work.payload,
                                        publish_trajectory=self.publish_trajectory,
                                        batch_size=len(works))
            future = v.client.send_goal_async(
                goal, feedback_callback=lambda fb, s=sent: self.heard(s))
            future.add_done_callback(
                lambda f, v=v, t=token, s=sent: self.on_goal_response(v, t, s, f))

    def heard(self, sent: Sent) -> None:
        sent.heard = time.monotonic()
        v = self.verifiers.get(sent.verifier)
        if v is not None:
            v.suspect_since = None

    def on_goal_response(self, v: Verifier, token: int, sent: Sent, future) -> None:
        handle = future.result()
        if handle is None or not handle.accepted:
            if v.in_flight.get(token) is sent:
                self.lose_one(v, token, "it rejected the goal")
            return
        # Even if given away meanwhile, its result counts when it comes first.
        sent.handle, sent.heard = handle, time.monotonic()
        handle.get_result_async().add_done_callback(
            lambda f, s=sent: self.on_result(v, token, s, f))

    def on_result(self, v: Verifier, token: int, sent: Sent, future) -> None:
        response = future.result()
        mine = v.in_flight.get(token) is sent
        if response is None or response.status != GoalStatus.STATUS_SUCCEEDED:
            if mine:
                self.lose_one(v, token, f"goal ended with status "
                                        f"{getattr(response, 'status', 'unknown')}")
            return
        if mine:
            del v.in_flight[token]
        v.suspect_since = None
        self.publish(sent.work, response.result.outcome)
        self.tick()

    def lose_one(self, v: Verifier, token: int, why: str) -> None:
        sent = v.in_flight.pop(token)
        self.queue.requeue(sent.work)
        self.get_logger().warning(f"verifier {v.name}: {why}; reference {sent.work.key} "
                                  "goes to another verifier")

    def check_in_flight(self, now: float) -> None:
        for v in list(self.verifiers.values()):
            silent = [s for s in v.in_flight.values() if now - s.heard > self.heartbeat_timeout]
            late = [s for s in v.in_flight.values() if now - s.sent > self.result_timeout]
            if silent or late:
                why = (f"no feedback for {self.heartbeat_timeout:g} s" if silent
                       else f"no result within {self.result_timeout:g} s")
                self.get_logger().warning(f"verifier {v.name} lost: {why}")
                self.lose(v, why, suspect=True)

    # --- outcomes and statuses ---------------------------------------------------------
    def publish(self, work: Work, outcome: RolloutOutcome) -> None:
        req = self.queue.requests.get(work.key[0])
        if not self.queue.complete(work.key):
            return  # a duplicate: this reference's outcome is out already
        self.out_pub.publish(outcome)
        rid, index, retargeter = work.key
        progress = len(req.published) / req.expected if req and req.expected else 0.0
        if outcome.error:
            self.status(rid, RequestStatus.CANDIDATE_FAILED, outcome.error, index, progress)
        else:
            gates = ("PASS", "CAUTION", "REJECT")
            gate = gates[outcome.gate] if outcome.gate < len(gates) else str(outcome.gate)
            self.status(rid, RequestStatus.VERIFYING,
                        f"{retargeter}: {gate}, e = {outcome.tracking_error:.3f} rad "
                        f"(verifier {outcome.verifier_id})"
                        + ("" if outcome.upright else
                           f", fallen ({outcome.fallen_reason}) in {outcome.failed_part}"),
                        index, progress)

    def wait_without_verifiers(self, now: float) -> None:
        since = self.no_verifier_since if self.no_verifier_since is not None else now
        if now - since >= self.waiting_status_after:
            for req in self.queue.requests.values():
                if req.pending and not req.waiting_reported:
                    req.waiting_reported = True
                    self.status(req.request_id, RequestStatus.VERIFYING,
                                f"waiting for a verifier: none in the graph "
                                f"(/s3/verifiers/<id>/verify); {len(req.pending)} references "
                                f"wait up to {self.no_verifier_timeout:g} s")
        for work in self.queue.waited_too_long(now, since, self.no_verifier_timeout):
            self.publish(work, self.error_outcome(
                work.payload, f"no verifier in the graph for {self.no_verifier_timeout:g} s "
                              "(start one: the verifier node serves /s3/verifiers/<id>/verify)"))

    def status(self, request_id: str, state: int, message: str, candidate: int = -1,
               progress: float | None = None) -> None:
        if progress is None:
            req = self.queue.requests.get(request_id)
            progress = len(req.published) / req.expected if req and req.expected else 0.0
        publish_status(self, self.status_pub, request_id, state, message, candidate, progress)


def main(args: list[str] | None = None) -> int:
    return run_node(DispatcherNode, "dispatcher", args)


if __name__ == "__main__":
    sys.exit(main())
