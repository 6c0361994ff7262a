"""generator: prompt requests in, N candidate human motions out, each as soon as it is ready.

Subscribes ``/s3/prompt`` (s3_msgs/PromptRequest); publishes ``/s3/candidates``
(s3_msgs/MotionCandidate), ``/s3/status`` (s3_msgs/RequestStatus) and, for every request that
passed its checks, ``/s3/requests`` (the PromptRequest with its id assigned and N resolved,
before its first candidate: the selector learns from it what to expect). A second request
with the id of a live one (not yet DONE, FAILED or CANCELLED by any node) is refused. Requests are queued and
served one at a time by a worker thread, so the subscription keeps accepting while one is
generated. A bad request ends in a FAILED status naming the problem; the node serves on.

Parameters: ``backend`` (default procedural), ``num_candidates`` (default 8),
``max_num_candidates`` (32, at most 1000), ``max_prompt_chars`` (500, at most 10,000),
``file_root`` (folder the file backend resolves relative names against), ``file_roots`` (the
folders whose files the file backend serves; default: ``file_root`` alone, and nothing when
that is unset too), ``momask_checkpoints`` (MoMask's released ``checkpoints`` folder),
``momask_clip`` (OpenAI's ``ViT-B-32.pt``), ``momask_device`` (``cpu`` or e.g. ``cuda:0``).
All but the momask ones can be set while the node runs (``ros2 param set``, a parameter
client): they apply from the next request on. The momask ones are refused with the reason
(the model is loaded once); so is any value out of range, and then nothing is changed.

Batched backends (momask) sample the N candidates of a request as one batch and publish them
when the batch is done; the others publish each candidate as soon as it is made. A backend
that fails to load (missing checkpoints, say) fails that request with the reason and is tried
again on the next one. A ``momask`` default backend is loaded at start-up, in the worker, so
missing files show in the log at once and the first request does not wait for loading.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
import uuid
from dataclasses import replace

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from s3_msgs.msg import MotionCandidate, PromptRequest, RequestStatus

from s3.humanml3d import MotionClip

from s3_ros.convert import candidate_to_message
from s3_ros.node_runner import RELIABLE, publish_status, run_node
from s3.generation import BACKENDS, make_backend
from s3.generation.base import GenerationError, GeneratorBackend
from s3_generator.requests import GeneratorLimits, check_request



TERMINAL_STATES = (RequestStatus.DONE, RequestStatus.FAILED, RequestStatus.CANCELLED)

LIVE_LIMITS = {  # parameter -> (GeneratorLimits field, lowest, highest)
    "num_candidates": ("default_num_candidates", 1, 1000),
    "max_num_candidates": ("max_num_candidates", 1, 1000),
    "max_prompt_chars": ("max_prompt_chars", 1, 10_000),
}
"""Limits that can change while the node runs, with their sane ranges."""
FIXED_PARAMETERS = ("momask_checkpoints", "momask_clip", "momask_device")
"""Parameters of the momask backend: it is loaded once (seconds, GBs) and kept."""


class GeneratorNode(Node):
    def __init__(self) -> None:
        super().__init__("generator")
        self.limits = GeneratorLimits(
            default_num_candidates=int(self.declare_parameter("num_candidates", 8).value),
            max_num_candidates=int(self.declare_parameter("max_num_candidates", 32).value),
            max_prompt_chars=int(self.declare_parameter("max_prompt_chars", 500).value),
            default_backend=str(self.declare_parameter("backend", "procedural").value))
        self.file_root = str(self.declare_parameter("file_root", "").value) or None
        self.file_roots = [str(r) for r in self.declare_parameter(
            "file_roots", [""]).value if str(r)]
        self.momask_options = {
            "checkpoints": str(self.declare_parameter("momask_checkpoints", "").value),
            "clip": str(self.declare_parameter("momask_clip", "").value),
            "device": str(self.declare_parameter("momask_device", "cpu").value)}
        self.backends: dict[str, GeneratorBackend] = {}
        self.candidate_pub = self.create_publisher(MotionCandidate, "/s3/candidates", RELIABLE)
        self.status_pub = self.create_publisher(RequestStatus, "/s3/status", RELIABLE)
        self.request_pub = self.create_publisher(PromptRequest, "/s3/requests", RELIABLE)
        self.create_subscription(PromptRequest, "/s3/prompt", self.on_prompt, RELIABLE)
        self.create_subscription(RequestStatus, "/s3/status", self.on_status, RELIABLE)
        self.live_ids: set[str] = set()
        self.pending_ids: set[str] = set()  # queued or being generated
        self.ended_ids: set[str] = set()  # of those, ended by another node (cancelled, say)
        self.live_lock = threading.Lock()
        self.jobs: queue.Queue[PromptRequest | None] = queue.Queue()
        self.worker = threading.Thread(target=self.serve, daemon=True)
        self.worker.start()
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.get_logger().info(f"generator ready, backend {self.limits.default_backend}")

    def on_set_parameters(self, params) -> SetParametersResult:
        """Apply limits, the default backend and the file roots live; refuse the momask
        parameters and out-of-range values (then nothing changes)."""
        limits = self.limits
        file_root, file_roots = self.file_root, self.file_roots
        for p in params:
            if p.name in FIXED_PARAMETERS:
                return SetParametersResult(successful=False, reason=(
                    f"{p.name} cannot change while the generator runs: the momask backend is "
                    "loaded once; restart the node with the new value"))
            if p.name in LIVE_LIMITS:
                field, low, high = LIVE_LIMITS[p.name]
                if not low <= int(p.value) <= high:
                    return SetParametersResult(successful=False, reason=(
                        f"{p.name} {p.value} is outside {low}..{high}"))
                limits = replace(limits, **{field: int(p.value)})
            elif p.name == "backend":
                if str(p.value) not in BACKENDS:
                    return SetParametersResult(successful=False, reason=(
                        f"unknown generator backend {p.value!r}; known: {', '.join(BACKENDS)}"))
                limits = replace(limits, default_backend=str(p.value))
            elif p.name == "file_root":
                file_root = str(p.value) or None
            elif p.name == "file_roots":
                file_roots = [str(r) for r in p.value if str(r)]
        if limits.default_num_candidates > limits.max_num_candidates:
            return SetParametersResult(successful=False, reason=(
                f"num_candidates {limits.default_num_candidates} would exceed "
                f"max_num_candidates {limits.max_num_candidates}"))
        if (file_root, file_roots) != (self.file_root, self.file_roots):
            self.file_root, self.file_roots = file_root, file_roots
            self.backends.pop("file", None)  # rebuilt with the new roots on its next request
        if limits != self.limits:
            self.limits = limits
            self.get_logger().info(f"limits now {limits}")
        return SetParametersResult(successful=True)

    def on_prompt(self, msg: PromptRequest) -> None:
        if not msg.request_id:
            msg.request_id = uuid.uuid4().hex[:12]
        with self.live_lock:
            duplicate = msg.request_id in self.live_ids
            if not duplicate:
                self.live_ids.add(msg.request_id)
                self.pending_ids.add(msg.request_id)
        if duplicate:
            # Not a status of the live request: its candidates must not be confused with these.
            self.get_logger().warning(f"refused a second request with the live id "
                                      f"{msg.request_id!r}")
            self.status(msg.request_id, RequestStatus.CANDIDATE_FAILED,
                        f"refused a second request with the live id {msg.request_id!r} "
                        f"({msg.text[:60]!r}); the first one goes on")
            return
        self.status(msg.request_id, RequestStatus.ACCEPTED, f"queued: {msg.text[:80]!r}")
        self.jobs.put(msg)

    def on_status(self, msg: RequestStatus) -> None:
        """Forget a request once any node ended it, so its id may be used again."""
        if msg.state in TERMINAL_STATES:
            with self.live_lock:
                self.live_ids.discard(msg.request_id)
                if msg.node != self.get_name() and msg.request_id in self.pending_ids:
                    self.ended_ids.add(msg.request_id)

    def fail_pending(self, reason: str) -> None:
        """End every queued request FAILED with ``reason`` (the one being generated ends when
        its backend call returns): nothing accepted is left at ACCEPTED when the node stops."""
        queued = []
        while True:
            try:
                msg = self.jobs.get_nowait()
            except queue.Empty:
                break
            if msg is not None:
                queued.append(msg)
        for msg in queued:
            try:
                self.status(msg.request_id, RequestStatus.FAILED, f"{reason}; not generated")
            except Exception:  # the context may already be shut down by the signal
                self.get_logger().warning(f"could not report {msg.request_id} as failed")

    def forget_ended(self, request_id: str) -> None:
        """The request left the generator's hands (served or skipped)."""
        with self.live_lock:
            self.pending_ids.discard(request_id)
            self.ended_ids.discard(request_id)

    def ended(self, request_id: str) -> bool:
        """Whether another node ended (cancelled, failed) this request: stop working on it."""
        with self.live_lock:
            return request_id in self.ended_ids

    def preload(self) -> None:
        """Load a default backend with weights before the first request, so a missing file
        shows in the log at start-up and the first request is not slowed by loading."""
        name = self.limits.default_backend
        if name != "momask":
            return
        t0 = time.monotonic()
        try:
            self.backend(name)
        except Exception as exc:  # whatever happens here, the node must go on serving
            self.get_logger().error(f"{name} backend not loaded (requests will fail until the "
                                    f"files are there): {exc}")
            return
        self.get_logger().info(f"{name} backend loaded in {time.monotonic() - t0:.1f} s")

    def serve(self) -> None:
        self.preload()
        while rclpy.ok():
            msg = self.jobs.get()
            if msg is None:
                return
            if self.ended(msg.request_id):
                self.get_logger().info(f"request {msg.request_id} ended before it was served")
                self.forget_ended(msg.request_id)
                continue
            try:
                self.generate(msg)
            except GenerationError as exc:
                self.status(msg.request_id, RequestStatus.FAILED, str(exc))
            except Exception as exc:  # a backend bug must not kill the node
                self.get_logger().error(f"request {msg.request_id}: {exc!r}")
                self.status(msg.request_id, RequestStatus.FAILED, f"generator error: {exc!r}")
            finally:
                self.forget_ended(msg.request_id)

    def backend(self, name: str) -> GeneratorBackend:
        if name not in self.backends:
            roots = self.file_roots or ([self.file_root] if self.file_root else [])
            options = {"file": {"root": self.file_root, "roots": roots},
                       "momask": self.momask_options}.get(name, {})
            self.backends[name] = make_backend(name, **options)
        return self.backends[name]

    def generate(self, msg: PromptRequest) -> None:
        options = {o.key: o.value for o in msg.options}
        req = check_request(msg.text, msg.num_candidates, msg.seed, options, self.limits)
        backend = self.backend(req.backend)
        accepted = PromptRequest(request_id=msg.request_id, text=req.text,
                                 num_candidates=req.num_candidates, seed=req.seed,
                                 execute=msg.execute, options=list(msg.options))
        accepted.header.stamp = self.get_clock().now().to_msg()
        self.request_pub.publish(accepted)
        self.status(msg.request_id, RequestStatus.GENERATING,
                    f"{req.num_candidates} candidates with {req.backend}", progress=0.0)
        seeds = [req.seed + i for i in range(req.num_candidates)]
        if backend.batched:
            t0 = time.process_time()
            clips = backend.generate_batch(req.text, seeds, req.duration_s)
            per_clip = (time.process_time() - t0) / max(1, len(clips))
            for i, clip in enumerate(clips):
                self.publish_candidate(msg.request_id, req.text, i, req.num_candidates, clip,
                                       per_clip)
            return
        for i, seed in enumerate(seeds):
            if self.ended(msg.request_id):
                return
            t0 = time.process_time()
            clip = backend.generate(req.text, seed)
            self.publish_candidate(msg.request_id, req.text, i, req.num_candidates, clip,
                                   time.process_time() - t0)

    def publish_candidate(self, request_id: str, text: str, index: int, total: int,
                          clip: MotionClip, compute_time: float) -> None:
        out = candidate_to_message(clip, request_id, text, index, total)
        out.compute_time = float(compute_time)
        self.candidate_pub.publish(out)
        self.status(request_id, RequestStatus.GENERATING, f"candidate {index}: {clip.note[:200]}",
                    candidate=index, progress=(index + 1) / total)

    def status(self, request_id: str, state: int, message: str, candidate: int = -1,
               progress: float = 0.0) -> None:
        publish_status(self, self.status_pub, request_id, state, message, candidate, progress)

    def stop(self) -> None:
        self.fail_pending("the generator is shutting down")
        self.jobs.put(None)
        # Let the worker end before the interpreter does: with the momask backend, exiting while
        # the thread that ran torch is alive aborted the process ("terminate called without an
        # active exception", SIGABRT) instead of exiting 0.
        self.worker.join(timeout=10.0)


def main(args: list[str] | None = None) -> int:
    return run_node(GeneratorNode, "generator", args)

if __name__ == "__main__":
    sys.exit(main())
