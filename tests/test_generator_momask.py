"""The generator node serving the momask backend from random-weight checkpoints in the released
layout: N candidates as one batch; a partial checkpoint folder fails the request naming the
missing files, the node keeps serving, and it loads once the files are there."""

from pathlib import Path

import numpy as np
import pytest

from s3.launcher import NodeSpec

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("torch")
from ros_graph import prompt_client, running  # noqa: E402
from ros_graph import wait_for as spin_until  # noqa: E402
from s3_msgs.msg import Option, PromptRequest, RequestStatus  # noqa: E402

from s3.momask.random_checkpoints import write_checkpoint_tree, write_clip  # noqa: E402

LENGTH_FILE = Path("t2m") / "length_estimator" / "model" / "finest.tar"


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    root = tmp_path_factory.mktemp("momask_node")
    checkpoints = write_checkpoint_tree(root / "checkpoints")
    clip = write_clip(root / "ViT-B-32.pt")
    held_back = root / "finest.tar"
    (checkpoints / LENGTH_FILE).rename(held_back)        # start with a partial folder
    spec = NodeSpec(name="generator", command=["generator"], package="s3_generator",
                    parameters={"backend": "momask", "momask_checkpoints": str(checkpoints),
                                "momask_clip": str(clip)}, ready_timeout=60)
    with running([spec], "momask_client") as (node, _):
        pub, statuses, candidates = prompt_client(node)
        yield node, pub, statuses, candidates, checkpoints, held_back


def send(graph, request_id, text, n=0, seed=0, options=()):
    msg = PromptRequest(request_id=request_id, text=text, num_candidates=n, seed=seed)
    msg.options = [Option(key=k, value=v) for k, v in options]
    graph[1].publish(msg)


def failed(statuses, rid):
    return [s for s in statuses if s.request_id == rid and s.state == RequestStatus.FAILED]


def test_partial_folder_fails_naming_the_file_then_serves_once_complete(graph):
    node, _, statuses, candidates, checkpoints, held_back = graph
    send(graph, "partial", "a person waves", n=2)
    send(graph, "procedural_meanwhile", "a person squats", n=1, options=(("generator", "procedural"),))
    spin_until(node, lambda: failed(statuses, "partial"), timeout=120)
    message = failed(statuses, "partial")[0].message
    assert "length_estimator/model/finest.tar" in message and "missing" in message, message
    spin_until(node, lambda: any(c.request_id == "procedural_meanwhile" for c in candidates), 120)

    held_back.rename(checkpoints / LENGTH_FILE)
    send(graph, "batch", "a person walks forward and waves", n=3, seed=4)
    spin_until(node, lambda: len([c for c in candidates if c.request_id == "batch"]) == 3, 300)
    mine = sorted((c for c in candidates if c.request_id == "batch"), key=lambda c: c.candidate_index)
    assert [c.candidate_index for c in mine] == [0, 1, 2]
    for c in mine:
        assert c.generator == "momask" and c.seed == 4 and c.fps == 20.0 and c.num_joints == 22
        j = np.asarray(c.joint_positions).reshape(c.num_frames, 22, 3)
        assert np.isfinite(j).all() and c.num_frames % 4 == 0
    assert not failed(statuses, "batch")


def test_duration_option_and_its_errors(graph):
    node, _, statuses, candidates, _, _ = graph
    send(graph, "timed", "a person jumps", n=2, options=(("duration_s", "2.0"),))
    send(graph, "too_long", "a person jumps", n=1, options=(("duration_s", "20"),))
    send(graph, "not_a_number", "a person jumps", n=1, options=(("duration_s", "two"),))
    spin_until(node, lambda: len([c for c in candidates if c.request_id == "timed"]) == 2, 300)
    assert {c.num_frames for c in candidates if c.request_id == "timed"} == {40}
    spin_until(node, lambda: failed(statuses, "too_long") and failed(statuses, "not_a_number"), 60)
    assert "outside 0.2..9.8 s" in failed(statuses, "too_long")[0].message
    assert "not a number" in failed(statuses, "not_a_number")[0].message
