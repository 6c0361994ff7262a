"""selector: per request, choose one clip from all its rollout outcomes and execute it.

Subscribes ``/s3/requests`` (accepted PromptRequests, N resolved, from the generator),
``/s3/references`` (cached to stream the chosen one), ``/s3/outcomes``, ``/s3/status``,
``/s3/execution`` (the bridge's reports) and ``/s3/bridge/state``. Publishes ``/s3/status``,
``/s3/selection`` (s3_msgs/Selection, transient local depth 20), ``/s3/clip`` (ClipStream)
and, for goals of the action, ``/s3/prompt``. Serves the action ``/s3/execute``
(s3_msgs/ExecutePrompt) and ``/s3/get_request_status`` (s3_msgs/GetRequestStatus); calls
``/s3/bridge/cancel_clip``.

A request waits for N x R outcomes (R retargeters per candidate), less the candidates the
generator reported CANDIDATE_FAILED (R each) and the retargeter's CANDIDATE_FAILED (1 each),
or until ``deadline_s`` after it was accepted; then it selects among what arrived
(``s3.selection``, criterion ``criterion``) and says how many were missing. It ends in exactly
one terminal status from this node: DONE, FAILED with the reason, CANCELLED; a terminal status
from another node (the generator's FAILED) ends it here without a second one.

``execute: false`` -> SELECTING, Selection, DONE. ``execute: true`` -> the chosen clip (with the
3 s / 2 s stance blends of ``s3.stance_blend``) is sent as a ClipStream when the bridge is
ARMED and idle, clips queue in arrival order while it streams; EXECUTING while it plays, DONE
on the bridge's DONE, FAILED with the bridge's reason. A DISARMED or DAMPING bridge, or none
within ``bridge_timeout_s``, fails the request with that reason. No choice (all REJECT):
nothing is executed, FAILED with the best candidate's failure reason.

The option ``choose`` (``<candidate_index>:<retargeter>[:<reference_hash>]``, the operator's
choice, ``s3.selection.forced_choice``) executes exactly that candidate instead of the
criterion's when it arrived, is not REJECT under ``criterion`` and (with a hash) is that
reference; otherwise the request FAILS with the problem named and nothing is streamed (a
malformed value fails it at once). The Selection's reason says it was the operator's choice.

Cancel (the action's) works in every state: before a clip was sent the request ends CANCELLED
at once (later outcomes are ignored); a clip that was sent is cancelled at the bridge
(``/s3/bridge/cancel_clip``, retried until it answers) and the request ends CANCELLED when the
bridge reports it blended back. A request with the id of a live one is refused (the action's
goal is rejected; on ``/s3/requests`` the second one is ignored and a CANDIDATE_FAILED with
candidate -1 says so, as the generator does).

Every callback is short and nothing blocks: the action's execute callback is a coroutine
awaiting the request's end, so one single-threaded executor serves everything in order.

Parameters: ``deadline_s`` (120: per request, from its acceptance), ``criterion`` ("paper"),
``bridge_timeout_s`` (5: how old the bridge state may be, and how long a sent clip may wait
to start), ``queue_timeout_s`` (300: longest wait for a busy bridge), ``execution_margin_s``
(10: beyond the clip's duration with blends before a playing clip without an end report
fails), ``session_dir`` ("" = no session log; else every selection with a choice is written
there with ``s3.session_log``, executed = the request's execute flag, and the execution's
end recorded later), ``generator_node`` / ``retargeter_node`` ("generator",
"retargeter": name prefixes of the nodes whose CANDIDATE_FAILED drop R resp. 1 outcomes),
``dispatcher_node`` ("dispatcher"), ``stage_check_s`` (1: how often the stage nodes are looked
for in the graph).

A stage node that is lost (``s3_selector.stage_watch``: its /s3/status endpoint left the graph,
or a restarted process took its name) loses the work it held, so the requests waiting on it
end FAILED with that reason at once instead of at the deadline: on the generator, requests it
had not yet announced on /s3/requests and collecting ones whose last candidate it had not
reported; on the retargeter, collecting ones missing references; on the dispatcher, every
collecting one. (A dead verifier's work is redone by the dispatcher.)

``/s3/get_request_status`` with an empty request_id answers the most recently updated
request, with ``#k`` the k-th most recent (``#0`` is the latest), so a client lists them.
"""

from __future__ import annotations

import sys
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.task import Future
from s3_msgs.action import ExecutePrompt
from s3_msgs.msg import BridgeState, ClipStream, PromptRequest, RequestStatus, RolloutOutcome
from s3_msgs.msg import RobotReference as RobotReferenceMsg
from s3_msgs.msg import Selection as SelectionMsg
from s3_msgs.srv import CancelClip, GetRequestStatus

from s3.errors import S3Error
from s3.outcome import Outcome
from s3.robot_reference import RobotReference, reference_hash
from s3.selection import (CHOOSE_OPTION, Choice, RiskNormalizer, SelectionResult,
                          forced_choice, parse_choice, rank_function, select)
from s3.stance_blend import BLEND_IN_SECONDS, BLEND_OUT_SECONDS

from s3_ros.convert import (clip_stream_to_message, outcome_from_message,
                            reference_from_message, risk_features_from_message,
                            selection_to_message)
from s3_ros.node_runner import LATCHED as BRIDGE_STATE_QOS
from s3_ros.node_runner import RELIABLE, publish_status, run_node
from s3_ros.node_runner import SELECTION as SELECTION_QOS
from s3_selector.expected import ExpectedOutcomes
from s3_selector.stage_watch import StageWatch

TERMINAL = (RequestStatus.DONE, RequestStatus.FAILED, RequestStatus.CANCELLED)
STATE_NAMES = {RequestStatus.DONE: "DONE", RequestStatus.FAILED: "FAILED",
               RequestStatus.CANCELLED: "CANCELLED"}
BRIDGE_NAMES = {BridgeState.DISARMED: "DISARMED", BridgeState.DAMPING: "DAMPING",
                BridgeState.ARMED: "ARMED", BridgeState.STREAMING: "STREAMING",
                BridgeState.ARMING: "ARMING"}
TICK_S = 0.05
CANCEL_RETRY_S = 0.5
BRIDGE_DOWN_GRACE_S = 1.0  # a clip's bridge in DAMPING/DISARMED: wait this long for its report
MEMORY = 1000              # ended requests / statuses remembered


# Phases of a request in this node.
COLLECTING, QUEUED, SENT, PLAYING, ENDED = "collecting", "queued", "sent", "playing", "ended"


@dataclass
class Request:
    request_id: str
    prompt: str
    execute: bool
    accepted_at: float
    expect: ExpectedOutcomes
    retargeter_order: list[str] = field(default_factory=list)
    outcomes: dict[tuple[int, str], Outcome] = field(default_factory=dict)
    references: dict[tuple[int, str], RobotReference] = field(default_factory=dict)
    observed: set[tuple[int, str]] = field(default_factory=set)
    phase: str = COLLECTING
    selection: SelectionResult | None = None
    selection_msg: SelectionMsg | None = None
    clip_dir: Path | None = None
    queued_at: float = 0.0
    sent_at: float = 0.0
    started_at: float = 0.0
    clip_seconds: float = 0.0
    bridge_down_since: float | None = None
    cancel_requested: bool = False
    cancel_call_pending: bool = False
    cancel_last_try: float = -1e9
    generated: bool = False                    # the generator reported its last candidate
    choice: Choice | None = None               # the operator's forced choice (option choose)
    referenced: set[tuple[int, str]] = field(default_factory=set)

    def arrived(self) -> int:
        return sum(1 for (c, _) in self.outcomes if self.expect.counts(c))


@dataclass
class Goal:
    future: Future
    created_at: float
    handle: object = None


class SelectorNode(Node):
    def __init__(self) -> None:
        super().__init__("selector")
        self.deadline_s = float(self.declare_parameter("deadline_s", 120.0).value)
        self.criterion = str(self.declare_parameter("criterion", "paper").value)
        self.bridge_timeout_s = float(self.declare_parameter("bridge_timeout_s", 5.0).value)
        self.queue_timeout_s = float(self.declare_parameter("queue_timeout_s", 300.0).value)
        self.margin_s = float(self.declare_parameter("execution_margin_s", 10.0).value)
        session_dir = str(self.declare_parameter("session_dir", "").value)
        self.generator_node = str(self.declare_parameter("generator_node", "generator").value)
        self.retargeter_node = str(self.declare_parameter("retargeter_node", "retargeter").value)
        self.dispatcher_node = str(self.declare_parameter("dispatcher_node", "dispatcher").value)
        stage_check_s = float(self.declare_parameter("stage_check_s", 1.0).value)
        self.stages = StageWatch((self.generator_node, self.retargeter_node,
                                  self.dispatcher_node))
        self.stage_checked_at = time.monotonic()
        self.latest_at: dict[str, float] = {}     # when a status of the request came last
        try:
            rank_function(self.criterion)
        except ValueError as exc:
            raise S3Error(str(exc)) from exc
        self.session_dir = Path(session_dir) if session_dir else None
        self.session_log = None
        if self.session_dir is not None:
            try:
                from s3 import session_log
            except ImportError as exc:
                raise S3Error(f"session_dir is set but s3.session_log is unavailable: {exc}") from exc
            self.session_log = session_log

        self.normalizer = RiskNormalizer()
        self.requests: dict[str, Request] = {}
        self.exec_queue: list[str] = []            # request ids, arrival order
        self.goals: dict[str, Goal] = {}
        self.swallow: dict[str, float] = {}        # cancelled before the generator accepted
        self.orphans: dict[str, list] = {}         # traffic of requests not accepted yet
        self.orphan_time: dict[str, float] = {}
        self.ended: OrderedDict[str, int] = OrderedDict()
        self.latest: OrderedDict[str, RequestStatus] = OrderedDict()
        self.bridge: BridgeState | None = None
        self.bridge_at = -1e9

        self.status_pub = self.create_publisher(RequestStatus, "/s3/status", RELIABLE)
        self.selection_pub = self.create_publisher(SelectionMsg, "/s3/selection", SELECTION_QOS)
        self.clip_pub = self.create_publisher(ClipStream, "/s3/clip", RELIABLE)
        self.prompt_pub = self.create_publisher(PromptRequest, "/s3/prompt", RELIABLE)
        self.unsent_prompts: list[PromptRequest] = []  # goals waiting for a generator to match
        self.create_subscription(PromptRequest, "/s3/requests", self.on_request, RELIABLE)
        self.create_subscription(RobotReferenceMsg, "/s3/references", self.on_reference, RELIABLE)
        self.create_subscription(RolloutOutcome, "/s3/outcomes", self.on_outcome, RELIABLE)
        self.create_subscription(RequestStatus, "/s3/status", self.on_status, RELIABLE)
        self.create_subscription(RequestStatus, "/s3/execution", self.on_execution, RELIABLE)
        self.create_subscription(BridgeState, "/s3/bridge/state", self.on_bridge_state,
                                 BRIDGE_STATE_QOS)
        self.cancel_client = self.create_client(CancelClip, "/s3/bridge/cancel_clip")
        self.create_service(GetRequestStatus, "/s3/get_request_status", self.on_get_status)
        self.action = ActionServer(self, ExecutePrompt, "/s3/execute",
                                   execute_callback=self.execute_goal,
                                   goal_callback=self.on_goal, cancel_callback=self.on_cancel)
        self.create_timer(TICK_S, self.tick)
        self.create_timer(max(0.1, stage_check_s), self.check_stages)
        self.get_logger().info(
            f"selector ready: criterion {self.criterion}, deadline {self.deadline_s:g} s, "
            f"session log {self.session_dir or 'off'}")

    # --- bookkeeping ------------------------------------------------------------------------

    def is_live(self, request_id: str) -> bool:
        if request_id in self.goals:
            return True
        req = self.requests.get(request_id)
        if req is not None and req.phase != ENDED:
            return True
        last = self.latest.get(request_id)
        return last is not None and last.state not in TERMINAL

    def remember(self, table: OrderedDict, key: str, value) -> None:
        table[key] = value
        table.move_to_end(key)
        while len(table) > MEMORY:
            table.popitem(last=False)

    def status(self, request_id: str, state: int, message: str, candidate: int = -1,
               progress: float = 0.0) -> None:
        """Publish a status of this node and hand it to the request's action goal at once."""
        publish_status(self, self.status_pub, request_id, state, message, candidate, progress)
        msg = RequestStatus(request_id=request_id, state=state, node=self.get_name(),
                            candidate_index=int(candidate), message=message[:500],
                            progress=float(progress))
        msg.header.stamp = self.get_clock().now().to_msg()
        self.remember(self.latest, request_id, msg)  # at once: the id's liveness depends on it
        self.feedback(msg)

    def feedback(self, msg: RequestStatus) -> None:
        goal = self.goals.get(msg.request_id)
        # Nothing after the end: the terminal status is the goal's last feedback.
        if goal is not None and goal.handle is not None and not goal.future.done():
            goal.handle.publish_feedback(ExecutePrompt.Feedback(status=msg))

    # --- requests and their traffic ---------------------------------------------------------

    def on_request(self, msg: PromptRequest) -> None:
        rid = msg.request_id
        if not rid:
            self.get_logger().error("ignored an accepted request without request_id")
            return
        if self.swallow.pop(rid, None) is not None:
            return  # cancelled before the generator accepted it
        if rid in self.requests and self.requests[rid].phase != ENDED:
            self.get_logger().warning(f"refused a second request with the live id {rid!r}")
            self.status(rid, RequestStatus.CANDIDATE_FAILED,
                        f"selector refused a second request with the live id {rid!r} "
                        f"({msg.text[:60]!r}); the first one goes on")
            return
        options = {o.key: o.value for o in msg.options}
        order = [r.strip() for r in options.get("retargeters", "").split(",") if r.strip()]
        req = Request(request_id=rid, prompt=msg.text, execute=bool(msg.execute),
                      accepted_at=time.monotonic(),
                      expect=ExpectedOutcomes(num_candidates=max(0, int(msg.num_candidates))),
                      retargeter_order=order)
        self.requests[rid] = req
        self.ended.pop(rid, None)
        if CHOOSE_OPTION in options:
            try:
                req.choice = parse_choice(options[CHOOSE_OPTION])
            except ValueError as exc:
                self.orphans.pop(rid, None)
                self.orphan_time.pop(rid, None)
                self.end(req, RequestStatus.FAILED, f"{exc}; nothing executed")
                return
        for handler, item in self.orphans.pop(rid, []):
            handler(item)
        self.orphan_time.pop(rid, None)
        self.check_complete(req)

    def collecting(self, rid: str, handler, msg) -> Request | None:
        """The request ``msg`` belongs to if it still collects; buffers traffic of a request
        not accepted yet (topics from different nodes may arrive out of order)."""
        req = self.requests.get(rid)
        if req is None:
            if rid and rid not in self.ended:
                self.orphans.setdefault(rid, []).append((handler, msg))
                self.orphan_time.setdefault(rid, time.monotonic())
            return None
        return req if req.phase == COLLECTING else None

    def learn(self, req: Request, msg, retargeter: str) -> None:
        req.expect.learn(int(msg.num_candidates), int(msg.num_retargeters))
        if retargeter and retargeter not in req.retargeter_order:
            req.retargeter_order.append(retargeter)

    def observe(self, req: Request, key: tuple[int, str], msg) -> None:
        """Feed a candidate's risk features to the normaliser once per (request, key)."""
        features = risk_features_from_message(msg)
        if features is None or key in req.observed:
            return
        try:
            self.normalizer.observe(features)
            req.observed.add(key)
        except ValueError as exc:
            self.get_logger().warning(f"{req.request_id} {key}: risk features ignored: {exc}")

    def on_reference(self, msg: RobotReferenceMsg) -> None:
        req = self.collecting(msg.request_id, self.on_reference, msg)
        if req is None:
            return
        key = (int(msg.candidate_index), msg.retargeter)
        req.referenced.add(key)
        self.learn(req, msg, msg.retargeter)
        self.observe(req, key, msg)
        try:
            req.references[key] = reference_from_message(msg)
        except (ValueError, S3Error) as exc:
            # The verifier reports it as an errored outcome; it can never be streamed.
            self.get_logger().warning(f"{msg.request_id} {key}: bad reference not cached: {exc}")

    def on_outcome(self, msg: RolloutOutcome) -> None:
        req = self.collecting(msg.request_id, self.on_outcome, msg)
        if req is None:
            if msg.request_id in self.requests:
                self.get_logger().info(f"{msg.request_id}: outcome of candidate "
                                       f"{msg.candidate_index}/{msg.retargeter} came after "
                                       "the selection; ignored")
            return
        key = (int(msg.candidate_index), msg.retargeter)
        if key in req.outcomes:
            self.get_logger().warning(f"{msg.request_id}: a second outcome for {key} "
                                      f"(verifier {msg.verifier_id}) ignored; the first counts")
            return
        try:
            outcome = outcome_from_message(msg)
        except (ValueError, TypeError) as exc:
            outcome = Outcome(request_id=msg.request_id, candidate_index=key[0],
                              retargeter=key[1], verifier_id=msg.verifier_id,
                              error=f"malformed outcome: {exc}")
        self.learn(req, msg, msg.retargeter)
        self.observe(req, key, msg)
        req.outcomes[key] = outcome
        self.check_complete(req)

    def on_status(self, msg: RequestStatus) -> None:
        rid = msg.request_id
        last = self.latest.get(rid)
        # A late status of an ended request (say the generator's candidates of a request that
        # was cancelled) must not make it look live again; a new ACCEPTED starts a new one.
        stale = (rid in self.swallow and msg.node != self.get_name()) or (
            last is not None and last.state in TERMINAL and msg.state not in TERMINAL
            and msg.state != RequestStatus.ACCEPTED and self.requests.get(rid) is None)
        if not stale:
            self.remember(self.latest, rid, msg)
            self.latest_at[rid] = time.monotonic()
            if len(self.latest_at) > 2 * MEMORY:
                self.latest_at = {r: self.latest_at.get(r, 0.0) for r in self.latest}
        if msg.node == self.get_name():
            return  # already handed to the goal when published
        self.feedback(msg)
        if msg.state in TERMINAL:
            self.ended_elsewhere(rid, msg)
            return
        if msg.state == RequestStatus.CANDIDATE_FAILED and msg.candidate_index >= 0:
            self.apply_drop(msg)
        if msg.node.startswith(self.generator_node) and msg.progress >= 1.0:
            req = self.requests.get(rid)
            if req is not None:
                req.generated = True

    def apply_drop(self, msg: RequestStatus) -> None:
        """A CANDIDATE_FAILED: the outcomes that will not come."""
        req = self.collecting(msg.request_id, self.apply_drop, msg)
        if req is None:
            return
        if msg.node.startswith(self.generator_node):
            req.expect.drop_candidate(msg.candidate_index)
        elif msg.node.startswith(self.retargeter_node):
            req.expect.drop_one(msg.candidate_index)
        else:
            return  # a verifier's failure comes as an errored outcome, which counts
        self.check_complete(req)

    def ended_elsewhere(self, rid: str, msg: RequestStatus) -> None:
        """Another node ended the request (the generator's FAILED): end it here, silently."""
        req = self.requests.get(rid)
        if req is not None and req.phase != ENDED:
            if req.phase in (SENT, PLAYING):
                self.request_cancel(req)
            self.end(req, msg.state, f"{msg.node}: {msg.message}", publish=False)
        elif req is None and rid in self.goals:
            self.finish_goal(rid, msg.state, f"{msg.node}: {msg.message}", None)

    def check_complete(self, req: Request) -> None:
        expected = req.expect.expected
        if req.phase == COLLECTING and expected is not None and req.arrived() >= expected:
            self.decide(req)

    # --- selection --------------------------------------------------------------------------

    def decide(self, req: Request) -> None:
        pool = [o for o in req.outcomes.values() if req.expect.counts(o.candidate_index)]
        expected = req.expect.expected_at_least(len(pool))
        self.status(req.request_id, RequestStatus.SELECTING,
                    f"selecting among {len(pool)} of {expected} outcomes", progress=1.0)
        try:
            result = select(pool, request_id=req.request_id, prompt=req.prompt,
                            retargeters=req.retargeter_order, criterion=self.criterion,
                            normalizer=self.normalizer, num_expected=expected)
        except ValueError as exc:  # a bug, but the request must still end
            self.get_logger().error(f"{req.request_id}: selection failed: {exc}")
            self.end(req, RequestStatus.FAILED, f"selection failed: {exc}")
            return
        if req.choice is not None:
            result = forced_choice(result, req.choice)
        req.selection = result
        req.selection_msg = selection_to_message(result)
        req.selection_msg.header.stamp = self.get_clock().now().to_msg()
        self.selection_pub.publish(req.selection_msg)
        self.get_logger().info(f"{req.request_id}: {result.reason}")
        if not result.has_choice:
            self.end(req, RequestStatus.FAILED, result.reason)
            return
        self.write_session_log(req)
        if not req.execute:
            self.end(req, RequestStatus.DONE, f"dry run: {result.reason}")
            return
        req.phase = QUEUED
        req.queued_at = time.monotonic()
        self.exec_queue.append(req.request_id)

    def write_session_log(self, req: Request) -> None:
        if self.session_log is None:
            return
        chosen = req.selection.chosen
        ref = req.references.get(chosen.key)
        if ref is None:
            self.get_logger().warning(f"{req.request_id}: chosen reference {chosen.key} was "
                                      "not received; not written to the session log")
            return
        try:
            req.clip_dir = self.session_log.write_selected_clip(
                self.session_dir, request_id=req.request_id, prompt=req.prompt,
                outcome=chosen, reference=ref, executed=req.execute,
                selection_summary=req.selection.summary())
        except (OSError, ValueError, S3Error) as exc:
            self.get_logger().error(f"{req.request_id}: session log not written: {exc}")

    # --- execution --------------------------------------------------------------------------

    def on_bridge_state(self, msg: BridgeState) -> None:
        self.bridge = msg
        self.bridge_at = time.monotonic()

    def bridge_fresh(self, now: float) -> bool:
        return self.bridge is not None and now - self.bridge_at <= self.bridge_timeout_s

    def bridge_words(self) -> str:
        b = self.bridge
        return f"bridge {BRIDGE_NAMES.get(b.state, b.state)}" + (f": {b.reason}" if b.reason else "")

    def send_clip(self, req: Request) -> None:
        chosen = req.selection.chosen
        ref = req.references.get(chosen.key)
        if ref is None:
            self.end(req, RequestStatus.FAILED, f"the chosen reference (candidate "
                     f"{chosen.candidate_index} / {chosen.retargeter}) never arrived here; "
                     "it cannot be streamed")
            return
        if reference_hash(ref) != chosen.reference_hash:
            self.end(req, RequestStatus.FAILED, "the reference received for the choice does "
                     "not match the verified one (reference_hash differs); not streamed")
            return
        msg = clip_stream_to_message(ref, chosen, BLEND_IN_SECONDS, BLEND_OUT_SECONDS)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.clip_pub.publish(msg)
        req.phase = SENT
        req.sent_at = time.monotonic()
        req.clip_seconds = ref.duration + BLEND_IN_SECONDS + BLEND_OUT_SECONDS
        self.get_logger().info(f"{req.request_id}: clip sent (candidate "
                               f"{chosen.candidate_index} / {chosen.retargeter}, "
                               f"{req.clip_seconds:.1f} s with blends)")

    def on_execution(self, msg: RequestStatus) -> None:
        req = self.requests.get(msg.request_id)
        if req is None or req.phase not in (SENT, PLAYING):
            return
        if msg.state == RequestStatus.EXECUTING and req.phase == SENT:
            req.phase = PLAYING
            req.started_at = time.monotonic()
            self.status(req.request_id, RequestStatus.EXECUTING,
                        f"executing: {msg.message}" if msg.message else "executing")
        elif msg.state == RequestStatus.DONE:
            self.end(req, RequestStatus.DONE, f"executed: {msg.message}" if msg.message
                     else "executed, the robot stands")
        elif msg.state == RequestStatus.FAILED:
            self.end(req, RequestStatus.FAILED, f"bridge: {msg.message}")
        elif msg.state == RequestStatus.CANCELLED:
            self.end(req, RequestStatus.CANCELLED, f"cancelled, blended back: {msg.message}"
                     if msg.message else "cancelled, blended back to stance")

    def tick(self) -> None:
        self.send_prompts()
        now = time.monotonic()
        for req in list(self.requests.values()):
            if req.phase == COLLECTING and now - req.accepted_at > self.deadline_s:
                self.get_logger().warning(f"{req.request_id}: deadline of {self.deadline_s:g} s "
                                          "passed; selecting among what arrived")
                self.decide(req)
        for rid, goal in list(self.goals.items()):
            if (rid not in self.requests and not goal.future.done()
                    and now - goal.created_at > self.deadline_s):
                self.swallow[rid] = now
                self.status(rid, RequestStatus.FAILED, f"the generator did not accept the "
                            f"request within {self.deadline_s:g} s (is it running?)")
                self.finish_goal(rid, RequestStatus.FAILED, "the generator did not accept "
                                 f"the request within {self.deadline_s:g} s", None)
        self.advance_queue(now)
        for req in self.requests.values():
            if req.cancel_requested and req.phase in (SENT, PLAYING):
                self.try_cancel(req, now)
        for rid, t in list(self.orphan_time.items()):
            if now - t > self.deadline_s:
                self.orphans.pop(rid, None)
                self.orphan_time.pop(rid, None)
        for rid, t in list(self.swallow.items()):
            if now - t > 2 * self.deadline_s:
                del self.swallow[rid]

    def advance_queue(self, now: float) -> None:
        """Drive the head of the execution queue one step."""
        self.exec_queue = [r for r in self.exec_queue if r in self.requests]
        if not self.exec_queue:
            return
        req = self.requests[self.exec_queue[0]]
        fresh = self.bridge_fresh(now)
        if req.phase == QUEUED:
            if not fresh:
                if now - req.queued_at > self.bridge_timeout_s:
                    what = ("no bridge state" if self.bridge is None
                            else f"the bridge state is {now - self.bridge_at:.1f} s old")
                    self.end(req, RequestStatus.FAILED, f"{what} (waited "
                             f"{self.bridge_timeout_s:g} s; is the bridge running?); "
                             "nothing executed")
                return
            b = self.bridge
            if b.state in (BridgeState.DISARMED, BridgeState.DAMPING):
                self.end(req, RequestStatus.FAILED, f"{self.bridge_words()}; nothing executed")
            elif b.state == BridgeState.ARMED and not b.request_id:
                self.send_clip(req)
            elif now - req.queued_at > self.queue_timeout_s:
                self.end(req, RequestStatus.FAILED, f"waited {self.queue_timeout_s:g} s for "
                         f"the bridge to be free ({self.bridge_words()}); nothing executed")
            return
        # The head's clip was sent: watch the bridge until it reports the end.
        if not fresh:
            self.request_cancel(req)
            self.end(req, RequestStatus.FAILED, f"lost the bridge state for more than "
                     f"{self.bridge_timeout_s:g} s during the clip")
            return
        if self.bridge.state in (BridgeState.DISARMED, BridgeState.DAMPING):
            req.bridge_down_since = req.bridge_down_since or now
            if now - req.bridge_down_since > BRIDGE_DOWN_GRACE_S:
                self.end(req, RequestStatus.FAILED, self.bridge_words())
                return
        else:
            req.bridge_down_since = None
        if req.phase == SENT and now - req.sent_at > self.bridge_timeout_s:
            self.request_cancel(req)
            self.end(req, RequestStatus.FAILED, f"the bridge did not start the clip within "
                     f"{self.bridge_timeout_s:g} s ({self.bridge_words()})")
        elif req.phase == PLAYING and now - req.started_at > req.clip_seconds + self.margin_s:
            self.request_cancel(req)
            self.end(req, RequestStatus.FAILED, f"the bridge reported no end "
                     f"{self.margin_s:g} s after the clip's {req.clip_seconds:.1f} s")

    # --- cancel -----------------------------------------------------------------------------

    def request_cancel(self, req: Request) -> None:
        req.cancel_requested = True
        self.try_cancel(req, time.monotonic())

    def try_cancel(self, req: Request, now: float) -> None:
        """Ask the bridge to stop the clip; retried until it accepts or reports an end."""
        if req.cancel_call_pending or now - req.cancel_last_try < CANCEL_RETRY_S:
            return
        if not self.cancel_client.service_is_ready():
            req.cancel_last_try = now
            self.get_logger().warning(f"{req.request_id}: /s3/bridge/cancel_clip is not "
                                      "available; retrying")
            return
        req.cancel_call_pending = True
        req.cancel_last_try = now
        future = self.cancel_client.call_async(CancelClip.Request(request_id=req.request_id))

        def answered(f, req=req):
            req.cancel_call_pending = False
            response = f.result()
            if response is not None and response.success:
                req.cancel_requested = False  # the bridge blends back and reports CANCELLED
            elif req.phase != ENDED:
                self.get_logger().info(f"{req.request_id}: cancel_clip refused "
                                       f"({response.message if response else 'no answer'}); "
                                       "retrying")
        future.add_done_callback(answered)

    def cancel(self, rid: str) -> bool:
        """Cancel request ``rid`` wherever it is; False if it already ended."""
        req = self.requests.get(rid)
        if req is None or req.phase == ENDED:
            if rid in self.goals and req is None and not self.goals[rid].future.done():
                self.swallow[rid] = time.monotonic()  # its later /s3/requests is stale
                self.status(rid, RequestStatus.CANCELLED, "cancelled before generation")
                self.finish_goal(rid, RequestStatus.CANCELLED, "cancelled before generation", None)
                return True
            return False
        if req.phase in (COLLECTING, QUEUED):
            self.end(req, RequestStatus.CANCELLED, "cancelled before execution"
                     + (" (outcomes coming later are ignored)" if req.phase == COLLECTING else ""))
        else:
            self.status(rid, RequestStatus.EXECUTING, "cancel requested: blending back to stance")
            self.request_cancel(req)
        return True

    # --- the end of a request ---------------------------------------------------------------

    def end(self, req: Request, state: int, message: str, publish: bool = True) -> None:
        """The one end of ``req``: its terminal status (unless another node published it),
        the session log's execution result, the action's result."""
        if req.phase == ENDED:
            return
        executed_phase = req.phase in (SENT, PLAYING)
        req.phase = ENDED
        req.references.clear()
        self.remember(self.ended, req.request_id, state)
        # The log first, so whoever sees the terminal status finds the log complete.
        if req.clip_dir is not None and req.execute and self.session_log is not None:
            try:
                self.session_log.update_executed(
                    req.clip_dir, STATE_NAMES[state],
                    message if executed_phase else f"not executed: {message}")
            except (OSError, ValueError, S3Error) as exc:
                self.get_logger().error(f"{req.request_id}: session log not updated: {exc}")
        if publish:
            self.status(req.request_id, state, message, progress=1.0)
        self.finish_goal(req.request_id, state, message, req.selection_msg)
        # Forget the request's data; keep a few ended ones for late traffic.
        del self.requests[req.request_id]

    def finish_goal(self, rid: str, state: int, message: str,
                    selection: SelectionMsg | None) -> None:
        goal = self.goals.get(rid)
        if goal is not None and not goal.future.done():
            goal.future.set_result((state, message, selection))

    # --- the action and the status service --------------------------------------------------

    def on_goal(self, goal: ExecutePrompt.Goal) -> GoalResponse:
        request = goal.request
        if not request.request_id:
            request.request_id = uuid.uuid4().hex[:12]
        if self.is_live(request.request_id):
            self.get_logger().warning(f"refused a goal with the live request id "
                                      f"{request.request_id!r}")
            return GoalResponse.REJECT
        self.goals[request.request_id] = Goal(future=Future(), created_at=time.monotonic())
        self.ended.pop(request.request_id, None)
        return GoalResponse.ACCEPT

    def generator_matched(self) -> bool:
        """Whether a generator's /s3/prompt subscription is matched with the prompt publisher.

        A generator is a node that publishes /s3/requests. Other nodes subscribe to /s3/prompt
        too (the recorder does), so a matched subscriber alone proves nothing: at least one
        more reader than there are non-generator subscribers must be matched."""
        generators = {(i.node_name, i.node_namespace)
                      for i in self.get_publishers_info_by_topic("/s3/requests")}
        subscribers = self.get_subscriptions_info_by_topic("/s3/prompt")
        others = sum((i.node_name, i.node_namespace) not in generators for i in subscribers)
        return (len(subscribers) > others
                and self.prompt_pub.get_subscription_count() > others)

    def send_prompts(self) -> None:
        """Publish the goals' prompts once a generator subscribes: a prompt published before
        discovery matched the generator would be lost, and the goal would wait its deadline."""
        if not self.unsent_prompts or not self.generator_matched():
            return
        for request in self.unsent_prompts:
            goal = self.goals.get(request.request_id)
            if goal is None or goal.future.done():
                continue  # cancelled before a generator was there
            request.header.stamp = self.get_clock().now().to_msg()
            self.prompt_pub.publish(request)
        self.unsent_prompts.clear()

    def on_cancel(self, goal_handle) -> CancelResponse:
        rid = goal_handle.request.request.request_id
        return CancelResponse.ACCEPT if self.cancel(rid) else CancelResponse.REJECT

    async def execute_goal(self, goal_handle) -> ExecutePrompt.Result:
        request: PromptRequest = goal_handle.request.request
        rid = request.request_id
        goal = self.goals[rid]
        goal.handle = goal_handle
        if not goal.future.done():  # a cancel may have come first
            self.unsent_prompts.append(request)
            self.send_prompts()
        try:
            state, message, selection = await goal.future
        finally:
            self.goals.pop(rid, None)
        if state == RequestStatus.DONE:
            goal_handle.succeed()
        elif state == RequestStatus.CANCELLED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return ExecutePrompt.Result(request_id=rid, state=state, message=message[:500],
                                    selection=selection or SelectionMsg(request_id=rid))

    # --- stage nodes that die ------------------------------------------------------------

    def check_stages(self) -> None:
        # Requests that came after the previous look may be with a restarted process
        # already: only older ones are known to be lost (newer ones keep their deadline).
        since, self.stage_checked_at = self.stage_checked_at, time.monotonic()
        endpoints = [(i.node_name, bytes(i.endpoint_gid))
                     for i in self.get_publishers_info_by_topic("/s3/status")]
        for lost in self.stages.update(endpoints):
            self.get_logger().warning(f"stage node {lost.node} {lost.why}: failing the "
                                      "requests that waited on it")
            self.fail_held(lost.stage, since, f"the {lost.node} node {lost.why} (its process "
                           "ended or was replaced) while this request waited on it; its work "
                           "on the request is lost")

    def fail_held(self, stage: str, since: float, reason: str) -> None:
        """End every request from before ``since`` whose work the lost ``stage`` node held
        (see the module doc)."""
        for req in list(self.requests.values()):
            if req.phase != COLLECTING or req.accepted_at > since:
                continue
            expected = req.expect.expected
            held = (stage == self.dispatcher_node
                    or (stage == self.generator_node and not req.generated)
                    or (stage == self.retargeter_node
                        and (expected is None or len(req.referenced) < expected)))
            if held:
                self.end(req, RequestStatus.FAILED, reason)
        if stage != self.generator_node:
            return
        # Not yet announced on /s3/requests: goals, and prompts the generator only ACCEPTED.
        pending = {rid for rid, g in self.goals.items()
                   if not g.future.done() and g.created_at <= since}
        pending |= {rid for rid, last in self.latest.items()
                    if last.state not in TERMINAL and last.node.startswith(stage)
                    and self.latest_at.get(rid, 0.0) <= since}
        for rid in pending - set(self.requests):
            self.swallow[rid] = time.monotonic()  # its later /s3/requests would be stale
            self.status(rid, RequestStatus.FAILED, reason)
            self.finish_goal(rid, RequestStatus.FAILED, reason, None)

    def on_get_status(self, request, response):
        rid = request.request_id
        if rid == "" or (rid.startswith("#") and rid[1:].isdigit()):
            k = int(rid[1:]) if rid else 0
            ids = list(reversed(self.latest))
            rid = ids[k] if k < len(ids) else None
        last = self.latest.get(rid) if rid is not None else None
        response.found = last is not None
        if last is not None:
            response.status = last
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(SelectorNode, "selector", args)


if __name__ == "__main__":
    sys.exit(main())
