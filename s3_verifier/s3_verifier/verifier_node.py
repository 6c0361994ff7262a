"""verifier: one member of the verifier pool; rolls out the references it is sent.

Serves the action ``/s3/verifiers/<verifier_id>/verify`` (s3_msgs/action/VerifyReference: goal
a RobotReference, result its RolloutOutcome; one action name per verifier, so that a goal
reaches exactly one). The dispatcher (dispatcher_node.py) finds verifiers by that name in the
graph, so a verifier started anywhere on the ROS domain joins the pool. Goals accepted within
``batch_window`` seconds (up to ``max_batch``, or the goal's batch_size) are rolled out in
lockstep with one batched policy call per tick; the outcomes are bit-identical to rolling each
out alone. While it holds a goal the verifier sends feedback every ``heartbeat_period`` s:
the dispatcher takes silence for death and gives the work to another verifier.

A bad reference or an unavailable policy still gives a result: an outcome with ``error`` set.
References are checked against ``s3.bounds`` before any rollout (50 Hz exactly, at most
``max_duration_s``, finite and grounded base positions travelling no faster than a sprinter);
rate and length come from the message's fields, before any array is built.

Parameters: ``policy`` (wbc, the weight-free whole-body controller, by default; sonic; pd),
``deployment_policy`` (the policy the bridge runs, default sonic: outcomes from any other
policy carry policy_is_deployment = false and the node warns loudly), ``sonic_model_dir``,
``sonic_prune_encoder`` (run only the encoder's G1 branch, checked identical at load),
``sonic_batch_models`` (give the release's batch-1 models a batch axis: one call per tick),
``publish_trajectory`` (always include the achieved trajectory; a goal can ask for it too),
``batch_window`` (s), ``max_batch``, ``heartbeat_period`` (s), ``mjcf``, ``verifier_id``
(default: the node name; letters, digits and _), ``max_duration_s`` (longest reference
accepted; default and ceiling ``s3.bounds.MAX_DURATION_S`` = 60 s). ``batch_window``,
``max_batch``, ``publish_trajectory`` and ``max_duration_s`` can be set while the node runs;
the others are refused with the reason (policy, model and action name are set up once).
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from dataclasses import dataclass

import rclpy
from rclpy.action import ActionServer
from rclpy.action.server import ServerGoalHandle
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from s3_msgs.action import VerifyReference
from s3_msgs.msg import RolloutOutcome
from s3_msgs.msg import RobotReference as RobotReferenceMsg

from s3 import bounds
from s3.errors import S3Error
from s3.g1_model import G1ModelConfig, load_g1
from s3.outcome import Outcome, outcome_from_verdict
from s3.robot_reference import RobotReference, reference_hash

from s3_ros.convert import (outcome_to_message, reference_from_message,
                            risk_features_from_message)
from s3_ros.node_runner import run_node
from s3_ros.verifier_actions import VERIFIER_ID, action_name
from s3.policies.registry import make_policy
from s3.rollout import RolloutResult, rollout_batch

LIVE_PARAMETERS = {"batch_window": "window", "max_batch": "max_batch",
                   "publish_trajectory": "publish_trajectory", "max_duration_s": "max_duration_s"}
"""Parameters that can change while the node runs -> the attribute holding each."""


def live_parameter_problem(name: str, value) -> str:
    """'' if ``value`` is acceptable for the live parameter ``name``, else why not."""
    if name == "max_batch" and int(value) < 1:
        return f"max_batch {value} must be at least 1"
    if name == "batch_window" and not 0.0 <= float(value) <= 10.0:
        return f"batch_window {value} s is outside 0..10 s"
    if name == "max_duration_s" and not 0.0 < float(value) <= bounds.MAX_DURATION_S:
        return (f"max_duration_s {value} is outside (0, {bounds.MAX_DURATION_S:g}] s "
                "(s3.bounds.MAX_DURATION_S is the ceiling)")
    return ""


@dataclass
class Job:
    """A goal this verifier holds: queued, rolling out, then answered."""

    handle: ServerGoalHandle
    msg: RobotReferenceMsg
    trajectory: bool
    batch_size: int
    accepted: float                      # [s] monotonic
    stage: str = "queued"
    rolling_with: int = 0                # robots in its lockstep batch
    outcome: RolloutOutcome | None = None


class VerifierNode(Node):
    def __init__(self) -> None:
        super().__init__("verifier")
        self.policy_name = str(self.declare_parameter("policy", "wbc").value)
        self.deployment = str(self.declare_parameter("deployment_policy", "sonic").value)
        model_dir = str(self.declare_parameter("sonic_model_dir", "").value)
        self.sonic_options = {
            "sonic_prune_encoder": bool(self.declare_parameter("sonic_prune_encoder", False).value),
            "sonic_batch_models": bool(self.declare_parameter("sonic_batch_models", False).value)}
        self.publish_trajectory = bool(self.declare_parameter("publish_trajectory", False).value)
        self.window = float(self.declare_parameter("batch_window", 0.2).value)
        self.max_batch = int(self.declare_parameter("max_batch", 8).value)
        heartbeat = float(self.declare_parameter("heartbeat_period", 0.25).value)
        mjcf = str(self.declare_parameter("mjcf", "").value)
        self.verifier_id = str(self.declare_parameter("verifier_id", "").value) or self.get_name()
        if not VERIFIER_ID.fullmatch(self.verifier_id):
            raise S3Error(f"verifier_id {self.verifier_id!r} must be letters, digits and _ "
                          "(it names the action /s3/verifiers/<verifier_id>/verify)")
        self.max_duration_s = float(self.declare_parameter("max_duration_s",
                                                           bounds.MAX_DURATION_S).value)
        if self.max_batch < 1 or not 0.0 <= self.window <= 10.0 or not 0.01 <= heartbeat <= 5.0:
            raise S3Error("max_batch must be >= 1, batch_window within 0..10 s and "
                          "heartbeat_period within 0.01..5 s")
        problem = live_parameter_problem("max_duration_s", self.max_duration_s)
        if problem:
            raise S3Error(problem)
        self.g1 = load_g1(G1ModelConfig(mjcf=mjcf or None))
        self.model_dir = model_dir
        self.policy = None
        self.load_policy()
        if self.policy_name != self.deployment:
            self.get_logger().warning(
                f"VERIFYING WITH '{self.policy_name}', NOT THE DEPLOYMENT POLICY "
                f"'{self.deployment}': outcomes say so (policy_is_deployment = false)")
        self.jobs: queue.Queue[Job | None] = queue.Queue()
        self.held: dict[bytes, Job] = {}         # goal id -> job, until its result is sent
        self.answered: list[Job] = []            # done by the worker, result not sent yet
        self.lock = threading.Lock()
        # The worker wakes the executor through this guard; all goal-handle calls stay on the
        # executor's thread. A goal is only executed once its outcome exists, so no callback
        # ever blocks (an awaiting coroutine would spin the single-threaded executor).
        self.wake = self.create_guard_condition(self.send_answers)
        self.server = ActionServer(self, VerifyReference, action_name(self.verifier_id),
                                   execute_callback=self.finish_goal,
                                   handle_accepted_callback=self.accept)
        self.create_timer(heartbeat, self.heartbeat)
        threading.Thread(target=self.serve, daemon=True).start()
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.get_logger().info(f"verifier {self.verifier_id} ready on "
                               f"{action_name(self.verifier_id)}, policy {self.policy_name}")

    def on_set_parameters(self, params) -> SetParametersResult:
        """Apply the batching, trajectory and bound parameters live; refuse the others."""
        for p in params:
            if p.name not in LIVE_PARAMETERS:
                return SetParametersResult(successful=False, reason=(
                    f"{p.name} cannot change while the verifier runs (policy, model, action "
                    f"name and heartbeat timer are set up once); restart the node with the new "
                    f"value. Live: {', '.join(LIVE_PARAMETERS)}"))
            problem = live_parameter_problem(p.name, p.value)
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        for p in params:
            setattr(self, LIVE_PARAMETERS[p.name], type(getattr(self, LIVE_PARAMETERS[p.name]))(
                p.value))
            self.get_logger().info(f"{p.name} is now {p.value}")
        return SetParametersResult(successful=True)

    def load_policy(self) -> str:
        """Load the policy if it is not loaded; '' on success, else the reason (the node
        serves on and fails references with it, and tries again on the next batch)."""
        if self.policy is not None:
            return ""
        try:
            self.policy = make_policy(self.policy_name, self.model_dir, g1=self.g1,
                                      **self.sonic_options)
        except S3Error as exc:
            self.get_logger().error(f"policy {self.policy_name!r} unavailable: {exc}")
            return str(exc)
        return ""

    # --- executor thread ---------------------------------------------------------------
    def accept(self, handle: ServerGoalHandle) -> None:
        goal = handle.request
        job = Job(handle=handle, msg=goal.reference,
                  trajectory=bool(goal.publish_trajectory) or self.publish_trajectory,
                  batch_size=int(goal.batch_size), accepted=time.monotonic())
        with self.lock:
            self.held[bytes(handle.goal_id.uuid)] = job
        self.jobs.put(job)

    def heartbeat(self) -> None:
        now = time.monotonic()
        with self.lock:
            jobs = list(self.held.values())
        for job in jobs:
            job.handle.publish_feedback(VerifyReference.Feedback(
                stage=job.stage, batch_size=job.rolling_with, elapsed=now - job.accepted))

    def send_answers(self) -> None:
        with self.lock:
            done, self.answered = self.answered, []
        for job in done:
            job.handle.execute()  # runs finish_goal, which returns the outcome

    def finish_goal(self, handle: ServerGoalHandle) -> VerifyReference.Result:
        with self.lock:
            job = self.held.pop(bytes(handle.goal_id.uuid))
        handle.succeed()
        return VerifyReference.Result(outcome=job.outcome)

    # --- worker thread -----------------------------------------------------------------
    def next_batch(self) -> list[Job] | None:
        first = self.jobs.get()
        if first is None:
            return None
        batch = [first]
        wanted = min(self.max_batch, first.batch_size or self.max_batch)
        deadline = time.monotonic() + self.window
        while len(batch) < wanted:
            try:
                job = self.jobs.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            if job is None:
                self.jobs.put(None)
                break
            batch.append(job)
        return batch

    def serve(self) -> None:
        while rclpy.ok():
            batch = self.next_batch()
            if batch is None:
                return
            self.verify(batch)
            with self.lock:
                self.answered.extend(batch)
            self.wake.trigger()

    def verify(self, batch: list[Job]) -> None:
        """Set every job's outcome: a rollout verdict, or the error."""
        good, refs = [], []
        for job in batch:
            try:
                # Rate and length from the fields first: a refused reference costs no array.
                bounds.check_reference_header(job.msg.fps, int(job.msg.num_frames),
                                              self.max_duration_s)
                ref = reference_from_message(job.msg)
                bounds.check_reference_coordinates(ref.base_pos, ref.fps)
                refs.append(ref)
                good.append(job)
            except (ValueError, S3Error) as exc:
                job.outcome = self.failure(job.msg, f"bad reference: {exc}")
        if not refs:
            return
        problem = self.load_policy()
        if problem:
            for job in good:
                job.outcome = self.failure(job.msg, f"policy {self.policy_name!r} unavailable: "
                                                    f"{problem}")
            return
        for job in good:
            job.stage, job.rolling_with = "rolling out", len(good)
        try:
            results = rollout_batch(self.g1, self.policy, refs)
        except Exception as exc:  # a policy failure must not stop the node
            self.get_logger().error(f"rollout failed: {exc!r}")
            for job in good:
                job.outcome = self.failure(job.msg, f"rollout failed: {exc}")
            return
        for job, ref, result in zip(good, refs, results):
            job.outcome = self.to_message(job, ref, result)

    def to_message(self, job: Job, ref: RobotReference, result: RolloutResult) -> RolloutOutcome:
        msg = job.msg
        o = outcome_from_verdict(
            result.verdict, request_id=msg.request_id, candidate_index=msg.candidate_index,
            retargeter=msg.retargeter, verifier_id=self.verifier_id, policy=result.policy,
            policy_is_deployment=result.policy == self.deployment,
            compute_time=result.cpu_seconds, reference_hash=reference_hash(ref),
            num_candidates=msg.num_candidates, num_retargeters=msg.num_retargeters,
            risk_features=risk_features_from_message(msg),
            fps=float(result.timeline.reference.fps), reference_lag=result.reference_lag,
            lag_bound_hit=result.lag_bound_hit)
        if job.trajectory:
            o.achieved_q = result.achieved_q
            o.achieved_base_pos = result.achieved_base_pos
            o.achieved_base_quat = result.achieved_base_quat
        out = outcome_to_message(o)
        out.header.stamp = self.get_clock().now().to_msg()
        return out

    def failure(self, msg: RobotReferenceMsg, reason: str) -> RolloutOutcome:
        o = Outcome(request_id=msg.request_id, candidate_index=msg.candidate_index,
                    retargeter=msg.retargeter, verifier_id=self.verifier_id,
                    policy=self.policy_name, error=reason,
                    policy_is_deployment=self.policy_name == self.deployment,
                    num_candidates=msg.num_candidates, num_retargeters=msg.num_retargeters)
        out = outcome_to_message(o)
        out.header.stamp = self.get_clock().now().to_msg()
        return out

    def stop(self) -> None:
        self.jobs.put(None)


def main(args: list[str] | None = None) -> int:
    return run_node(VerifierNode, "verifier", args)

if __name__ == "__main__":
    sys.exit(main())
