"""The replay report on the console's page (s3.console_replay): the replay report's per-clip
table of the recorder's log, an error named where the log cannot be read, and the watch that
reads the log again until each ended execution is in the report."""

import math

import numpy as np

from s3.console_replay import ReplayWatch, replay_summary
from s3.replay import report
from s3.replay.executions import ExecutedClip


def _clip(rid, sim_e, problem=""):
    return ExecutedClip(request_id=rid, prompt="a person waves", candidate_index=1,
                        retargeter="position_matching", policy="wbc", state="DONE", message="",
                        executing_ns=0, end_ns=1, sim_tracking_error=sim_e,
                        sim_max_tilt=math.radians(4.0), sim_gate=0, phase=np.zeros(3),
                        problem=problem)


def test_summary_is_the_replay_reports_table(tmp_path, monkeypatch):
    log = tmp_path / "rec"
    log.mkdir()
    clips = [_clip("a-x", 0.1234), _clip("b-x", math.nan, "no LowState covers it")]
    monkeypatch.setattr(report, "read_executions", lambda path: clips)
    s = replay_summary(log, clock=lambda: 7.0)
    assert s["columns"] == list(report.CLIP_COLUMNS) and s["error"] == ""
    assert s["rows"][0] == ["a-x", "a person waves", "1 (position_matching)", "DONE", "-",
                            "0.123", "n/a", "n/a", "n/a", "n/a", "4.0", "n/a"]
    assert s["request_ids"] == ["a-x", "b-x"] and s["made_at"] == 7.0
    assert s["problems"] == ["b-x: no LowState covers it"]
    assert s["pearson"].startswith("Pearson r (simulated e, executed e): n/a (n = 0")


def test_a_log_that_is_absent_or_unreadable_is_named(tmp_path):
    s = replay_summary(tmp_path / "elsewhere")
    assert s["rows"] == [] and "is not on this host" in s["error"]
    empty = tmp_path / "rec"
    empty.mkdir()
    s = replay_summary(empty)
    assert s["rows"] == [] and "holds no .mcap file" in s["error"]


def test_the_watch_reads_again_until_the_clip_is_in_the_report():
    w = ReplayWatch(attempts=3)
    assert not w.due
    w.ended("a-x")
    w.ended("b-x")
    w.update({"request_ids": []})  # flushed not yet
    assert w.due and w.pending == {"a-x": 2, "b-x": 2}
    w.update({"request_ids": ["a-x"]})
    assert w.pending == {"b-x": 1}
    w.update({"request_ids": ["a-x"]})  # b-x never ran: given up after 3 reads
    assert not w.due and w.summary == {"request_ids": ["a-x"]}
    w.ended("c-x")
    w.update({"request_ids": [], "error": "the recording is not on this host"})
    assert not w.due
