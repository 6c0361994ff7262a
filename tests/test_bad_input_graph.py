"""The adversarial prompts through the whole graph up to the selector (generator, retargeter,
dispatcher, verifier, selector; dry runs): every request ends in exactly one terminal status,
refused ones in the generator's FAILED naming the problem, and the graph serves on."""

import time

import numpy as np
import pytest

from s3.launcher import NodeSpec

rclpy = pytest.importorskip("rclpy")
from ros_graph import QOS, running, wait_for, warm_up_pipeline  # noqa: E402
from s3_msgs.msg import Option, PromptRequest, RequestStatus  # noqa: E402

TERMINAL = (RequestStatus.DONE, RequestStatus.FAILED, RequestStatus.CANCELLED)
DEFAULT_N = 2  # the generator's num_candidates here, so that N = 0 stays cheap

# request id -> (text, N, seed, options, a phrase of the generator's FAILED or None: accepted)
CASES = {
    "empty": ("", 1, 0, (), "empty"),
    "whitespace": ("  \t \n ", 1, 0, (), "empty"),
    "long": ("a" * 10_000, 1, 0, (), "at most 500"),
    "emoji": ("a person waves 👋", 1, 0, (), None),
    "control": ("a person\x07waves", 1, 0, (), "control character U+0007"),
    "escape": ("\x1b[2Ja person waves", 1, 0, (), "control character U+001B"),
    "n_default": ("a person claps", 0, 0, (), None),
    "n_negative": ("a person waves", -1, 0, (), "at least 1"),
    "n_1000": ("a person waves", 1000, 0, (), "maximum is 32"),
    "n_int32_max": ("a person waves", 2**31 - 1, 0, (), "maximum is 32"),
    "n_2pow31": ("a person waves", 2**31, 0, (), "at least 1"),  # wraps to -2^31 when sent
    "seed_overflow": ("a person waves", 2, 2**63 - 1, (), "out of range"),
    "unknown_option": ("a person waves", 1, 0, (("speed", "fast"),), "unknown request options"),
    "unknown_backend": ("a person waves", 1, 0, (("generator", "gpt"),), "unknown generator"),
    "missing_file": ("missing.npy", 1, 0, (("generator", "file"),), "names no .npy or .bvh"),
    "passwd": ("/etc/passwd", 1, 0, (("generator", "file"),), "names no .npy or .bvh"),
    "environ": ("/proc/self/environ", 1, 0, (("generator", "file"),), "names no .npy or .bvh"),
    # Serialization ends a string at a NUL, so "a person" arrives and is served; clients
    # refuse it before sending with s3.bounds.text_problem (tests/test_bad_input_bounds).
    "nul": ("a person\x00 walks off a cliff", 1, 0, (), None),
}


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    root = tmp_path_factory.mktemp("motions")
    specs = [
        NodeSpec(name="generator", command=["generator"], package="s3_generator",
                 parameters={"num_candidates": DEFAULT_N, "file_root": str(root)}),
        NodeSpec(name="retargeter", command=["retargeter"], package="s3_retarget",
                 parameters={"retargeters": ["direction"]}),
        NodeSpec(name="dispatcher", command=["dispatcher"], package="s3_verifier"),
        NodeSpec(name="verifier", command=["verifier"], package="s3_verifier",
                 parameters={"policy": "pd", "deployment_policy": "pd"}),
        NodeSpec(name="selector", command=["selector"], package="s3_selector"),
    ]
    with running(specs, "bad_input_client") as (node, out):
        statuses = []
        node.create_subscription(RequestStatus, "/s3/status", statuses.append, QOS)
        pub = node.create_publisher(PromptRequest, "/s3/prompt", QOS)
        wait_for(node, lambda: pub.get_subscription_count() >= 1
                 and node.count_subscribers("/s3/requests") >= 1, timeout=30)
        warm_up_pipeline(node, pub, statuses)
        yield node, pub, statuses, out


def test_int32_overflow_wraps_on_the_sender_side():
    # Python builds the message (field checks are off by default) and serialization wraps the
    # value modulo 2^32: 2^31 arrives as -2^31 (refused below, "at least 1"); the receiver
    # cannot tell 2^32 + 3 from 3, so clients must range-check before sending.
    from rclpy.serialization import deserialize_message, serialize_message
    wrapped = deserialize_message(serialize_message(PromptRequest(num_candidates=2**31)),
                                  PromptRequest)
    assert wrapped.num_candidates == -2**31


def test_every_adversarial_request_ends_in_exactly_one_terminal_status(graph):
    node, pub, statuses, out = graph
    for rid, (text, n, seed, options, _) in CASES.items():
        msg = PromptRequest(request_id=rid, text=text, num_candidates=n, seed=seed)
        msg.options = [Option(key=k, value=v) for k, v in options]
        pub.publish(msg)

    def terminals(rid):
        return [s for s in statuses if s.request_id == rid and s.state in TERMINAL]

    wait_for(node, lambda: all(terminals(rid) for rid in CASES), timeout=240,
             what=lambda: {rid: [(s.node, s.state, s.message) for s in statuses
                                 if s.request_id == rid]
                           for rid in CASES if not terminals(rid)})
    end = time.monotonic() + 3.0  # room for a second terminal status, which must not come
    wait_for(node, lambda: time.monotonic() > end)
    for rid, (_, _, _, _, refusal) in CASES.items():
        ends = terminals(rid)
        assert len(ends) == 1, (rid, [(s.node, s.state, s.message) for s in ends])
        if refusal is None:
            assert ends[0].node == "selector", (rid, ends[0].message)
        else:
            assert (ends[0].node, ends[0].state) == ("generator", RequestStatus.FAILED), rid
            assert refusal in ends[0].message, (rid, ends[0].message)
    # No traceback in any node's log, and the graph serves the next request.
    assert "Traceback" not in out.getvalue()
    pub.publish(PromptRequest(request_id="after", text="a person squats", num_candidates=1))
    wait_for(node, lambda: terminals("after"), timeout=120)
    assert len(terminals("after")) == 1 and terminals("after")[0].node == "selector", \
        [(s.state, s.message) for s in terminals("after")]
    accepted = [s for s in statuses if s.request_id == "n_default"
                and s.state == RequestStatus.GENERATING and s.candidate_index >= 0]
    assert {s.candidate_index for s in accepted} == set(range(DEFAULT_N))
    assert np.isfinite([s.progress for s in statuses]).all()


def test_dispatcher_refuses_references_out_of_bounds_and_takes_live_parameters(graph):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from s3_msgs.msg import RobotReference, RolloutOutcome
    from s3 import g1_spec
    node, _, statuses, _ = graph
    outcomes = []
    node.create_subscription(RolloutOutcome, "/s3/outcomes", outcomes.append, QOS)
    refs = node.create_publisher(RobotReference, "/s3/references", QOS)
    wait_for(node, lambda: refs.get_subscription_count() >= 1, timeout=10)
    t = 3
    ref = RobotReference(request_id="ref_slow", candidate_index=0, num_candidates=1,
                         num_retargeters=1, retargeter="direction", fps=0.001, num_frames=t,
                         joint_names=list(g1_spec.JOINT_NAMES))
    ref.joint_positions = np.zeros(t * 29, np.float32)
    ref.joint_velocities = np.zeros(t * 29, np.float32)
    ref.base_position = np.tile([0.0, 0.0, 0.79], t).astype(np.float32)
    ref.base_orientation = np.tile([1.0, 0.0, 0.0, 0.0], t).astype(np.float32)
    refs.publish(ref)
    wait_for(node, lambda: any(o.request_id == "ref_slow" for o in outcomes), timeout=10)
    (o,) = [o for o in outcomes if o.request_id == "ref_slow"]
    assert "fps is 0.001; it must be 50" in o.error and o.verifier_id == "dispatcher"
    # The status comes on another topic: it may arrive a little after the outcome.
    wait_for(node, lambda: any(s.request_id == "ref_slow" and s.state == RequestStatus.CANDIDATE_FAILED
                               for s in statuses), timeout=10)
    client = AsyncParameterClient(node, "dispatcher")
    assert client.wait_for_services(timeout_sec=10.0)
    for value, ok in ((Parameter("max_batch", value=4), True),
                      (Parameter("discovery_period", value=2.0), False),
                      (Parameter("max_duration_s", value=-1.0), False)):
        future = client.set_parameters([value])
        wait_for(node, future.done, timeout=10.0)
        (result,) = future.result().results
        assert result.successful == ok, (value.name, result.reason)
        assert ok or result.reason
