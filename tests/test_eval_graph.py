"""``./s3 eval --graph``: the rollouts on the verifier pool of a running graph give the rows of
the in-process runner (to float32, the outcome message's precision); with no verifier on the domain the run stops with the reason."""

import dataclasses

import pytest

from ros_graph import running
from s3.errors import S3Error
from s3.launcher import NodeSpec

from s3_eval import graph_pool
from s3_eval.captions import labelled
from s3_eval.run import RunConfig, run
from s3_eval.table import FIELD_NAMES, key_of, load_cached

PROMPTS = [labelled(0, "a person waves with the right hand"), labelled(1, "a person jumps up")]
CONFIG = RunConfig(n=1)


def verifier(name: str) -> NodeSpec:
    return NodeSpec(name=name, command=["verifier"], package="s3_verifier",
                    parameters={"policy": "wbc", "verifier_id": name}, ready_timeout=90)


def test_the_graph_pool_gives_the_in_process_rows_and_arrays(tmp_path):
    local = run(PROMPTS, CONFIG, tmp_path / "local", workers=1, progress=False)
    with running([verifier("verifier_a"), verifier("verifier_b")], "eval_client"):
        # Two local workers generate and retarget while the verifiers roll out.
        graph = run(PROMPTS, dataclasses.replace(CONFIG, graph=True), tmp_path / "graph",
                    workers=2, progress=False)
    assert all(r.error == "" for r in graph) and len(graph) == len(local) == 4
    for g, l in zip(graph, local):
        for name in FIELD_NAMES:
            a, b = getattr(g, name), getattr(l, name)
            if isinstance(a, float):  # the outcome message carries the verdict as float32
                assert a == pytest.approx(b, rel=1e-6, abs=1e-7, nan_ok=True), name
            else:
                assert a == b, name
    for row in local:
        a = load_cached(tmp_path / "local" / "cache", key_of(row))
        b = load_cached(tmp_path / "graph" / "cache", key_of(row))
        assert a.qpos_reference.shape == b.qpos_reference.shape
        assert abs(a.qpos_reference - b.qpos_reference).max() < 1e-12
        # The achieved trajectory comes back as float32.
        assert abs(a.qpos_rollout - b.qpos_rollout).max() < 1e-5


def test_without_a_verifier_the_graph_run_stops_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setattr(graph_pool, "DISCOVERY_TIMEOUT_S", 1.0)
    with pytest.raises(S3Error, match="no verifier on ROS domain"):
        run(PROMPTS, dataclasses.replace(CONFIG, graph=True), tmp_path, progress=False)
