"""retargeter: candidates in, one 50 Hz G1 reference per candidate and retargeter out.

Subscribes ``/s3/candidates`` (s3_msgs/MotionCandidate); publishes ``/s3/references``
(s3_msgs/RobotReference) and ``/s3/status``. Candidates are queued and retargeted by a worker
thread in arrival order, so candidate 0 is retargeted while the generator makes candidate 1.
A bad candidate (NaN, wrong joint count, too short, not human-sized, a degenerate skeleton
(``s3.retarget.source_check``: zero-length or collapsing bones, coincident hips or shoulders,
a pelvis or chest frame with parallel axes), outside the bounds of ``s3.bounds``: not 20 fps,
longer than ``max_duration_s``, not grounded, travelling faster than a sprinter) gets a
CANDIDATE_FAILED status with the reason, one per retargeter (each is an
outcome that will not come); the other candidates go on. Rate and length are checked from the
message's fields before any array is built.

Parameters: ``retargeters`` (list of names, default ["direction"]; "direction" and
"position" run both for every candidate, the union of the paper), ``mjcf`` (robot model,
empty = default G1), ``max_duration_s`` (longest candidate accepted, default and ceiling
``s3.bounds.MAX_DURATION_S`` = 60 s). ``max_duration_s`` can be set while the node runs
(``ros2 param set``); ``retargeters`` and ``mjcf`` cannot (the selector counts a request's
references by the retargeters named in them, and the model is loaded once): setting them is
refused with the reason.
"""

from __future__ import annotations

import queue
import sys
import threading
import time

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from s3_msgs.msg import MotionCandidate, RequestStatus
from s3_msgs.msg import RobotReference as RobotReferenceMsg

from s3 import bounds
from s3.errors import S3Error
from s3 import humanml3d as hm
from s3.g1_model import G1ModelConfig, load_g1
from s3.risk_features import risk_features

from s3_ros.convert import candidate_from_message, reference_to_message
from s3_ros.node_runner import RELIABLE, publish_status, run_node
from s3.retarget.base import RetargetError, Retargeter
from s3.retarget.registry import RETARGETERS, make_retargeter


FIXED_PARAMETERS = {
    "retargeters": "the selector counts each request's references by the retargeters named "
                   "in them, so the set must not change under a request",
    "mjcf": "the robot model is loaded once at start-up",
}
"""Parameters that cannot change while the node runs, and why."""


def duration_problem(value: float) -> str:
    """'' if ``value`` s is an acceptable max_duration_s, else why not."""
    if not 0.0 < value <= bounds.MAX_DURATION_S:
        return (f"max_duration_s {value:g} is outside (0, {bounds.MAX_DURATION_S:g}] s "
                "(s3.bounds.MAX_DURATION_S is the ceiling)")
    return ""


class RetargetNode(Node):
    def __init__(self) -> None:
        super().__init__("retargeter")
        self.default_names = list(self.declare_parameter("retargeters", ["direction"]).value)
        mjcf = str(self.declare_parameter("mjcf", "").value)
        self.max_duration_s = float(self.declare_parameter("max_duration_s",
                                                           bounds.MAX_DURATION_S).value)
        problem = duration_problem(self.max_duration_s)
        if problem:
            raise RetargetError(problem)
        unknown = [n for n in self.default_names if n not in RETARGETERS]
        if unknown:
            raise RetargetError(f"unknown retargeters {unknown}; known: {', '.join(RETARGETERS)}")
        self.g1 = load_g1(G1ModelConfig(mjcf=mjcf or None))
        self.retargeters: dict[str, Retargeter] = {}
        self.ref_pub = self.create_publisher(RobotReferenceMsg, "/s3/references", RELIABLE)
        self.status_pub = self.create_publisher(RequestStatus, "/s3/status", RELIABLE)
        self.create_subscription(MotionCandidate, "/s3/candidates", self.jobs_put, RELIABLE)
        self.jobs: queue.Queue[MotionCandidate | None] = queue.Queue()
        threading.Thread(target=self.serve, daemon=True).start()
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.get_logger().info(f"retargeter ready: {', '.join(self.default_names)}")

    def on_set_parameters(self, params) -> SetParametersResult:
        """Apply ``max_duration_s`` live; refuse the others (all or nothing)."""
        for p in params:
            if p.name in FIXED_PARAMETERS:
                return SetParametersResult(successful=False, reason=(
                    f"{p.name} cannot change while the retargeter runs: "
                    f"{FIXED_PARAMETERS[p.name]}; restart the node with the new value"))
            if p.name == "max_duration_s":
                problem = duration_problem(float(p.value))
                if problem:
                    return SetParametersResult(successful=False, reason=problem)
        for p in params:
            if p.name == "max_duration_s":
                self.max_duration_s = float(p.value)
                self.get_logger().info(f"max_duration_s is now {self.max_duration_s:g} s")
        return SetParametersResult(successful=True)

    def jobs_put(self, msg: MotionCandidate) -> None:
        self.jobs.put(msg)

    def retargeter(self, name: str) -> Retargeter:
        if name not in self.retargeters:
            self.retargeters[name] = make_retargeter(name, self.g1)
        return self.retargeters[name]

    def serve(self) -> None:
        while rclpy.ok():
            msg = self.jobs.get()
            if msg is None:
                return
            for name in self.default_names:
                try:
                    self.retarget_one(msg, name)
                except S3Error as exc:
                    self.status(msg, RequestStatus.CANDIDATE_FAILED, f"{name}: {exc}")
                except Exception as exc:  # a bug in one retargeter must not stop the node
                    self.get_logger().error(f"{msg.request_id}/{msg.candidate_index}: {exc!r}")
                    self.status(msg, RequestStatus.CANDIDATE_FAILED, f"{name}: error {exc!r}")

    def retarget_one(self, msg: MotionCandidate, name: str) -> None:
        # Rate and length first, from the fields: a refused candidate costs no array.
        bounds.check_candidate_header(msg.fps, int(msg.num_frames), self.max_duration_s)
        try:
            clip = candidate_from_message(msg)
            hm.validate(clip.joints)
        except ValueError as exc:
            raise RetargetError(f"malformed candidate: {exc}") from exc
        bounds.check_candidate_coordinates(clip.joints, clip.fps)
        t0 = time.process_time()
        ref = self.retargeter(name).retarget(clip)
        features = risk_features(clip.joints, ref).as_array()
        out = reference_to_message(ref, msg, num_retargeters=len(self.default_names),
                                   risk_features=features)
        out.compute_time = float(time.process_time() - t0)
        self.ref_pub.publish(out)
        self.status(msg, RequestStatus.RETARGETING,
                    f"{name}: {ref.num_frames} frames in {out.compute_time:.2f} s CPU")

    def status(self, cand: MotionCandidate, state: int, message: str) -> None:
        publish_status(self, self.status_pub, cand.request_id, state, message,
                       cand.candidate_index)

    def stop(self) -> None:
        self.jobs.put(None)


def main(args: list[str] | None = None) -> int:
    return run_node(RetargetNode, "retargeter", args)

if __name__ == "__main__":
    sys.exit(main())
