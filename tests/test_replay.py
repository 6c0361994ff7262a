"""``./s3 replay`` on a log of the simulated G1 that the test records itself: the graph of
s3_verifier/launch/execute_sim.yaml plus the recorder, two prompts executed, then the replay's
per-clip figures (executed tracking error close to, not identical with, the verifier's), the
Pearson r, the AUROC with a labels file, the plots and the report. Pure alignment and metric
rules are tested on synthetic streams without a graph."""

from __future__ import annotations

import io
import math
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from s3 import criteria, g1_spec
from s3.launcher import Launcher, NodeSpec, load_launch_file
from s3.replay import align
from s3.stance_blend import with_stance_blends

LAUNCH = ROOT / "s3_verifier" / "launch" / "execute_sim.yaml"
PROMPTS = (("rp_wave", "a person waves with the right hand"),
           ("rp_arms", "a person raises both arms"))
# The 2-core machine runs other engineers' graphs beside this one at times: the sim then stalls
# for over 150 ms (tests/test_chain.py's setting), which latches damping before any clip. The
# watchdog is not under test here; the replay of what ran is.
WATCHDOG_S = 0.4


def graph_specs(bag: Path, session_dir: Path) -> list[NodeSpec]:
    """execute_sim.yaml (one retargeter to keep it short) with the recorder started first."""
    specs = load_launch_file(LAUNCH)
    for spec in specs:
        if spec.name == "bridge":
            spec.parameters.update(lowstate_timeout=WATCHDOG_S, policy_timeout=WATCHDOG_S,
                                   base_state_timeout=WATCHDOG_S, stream_timeout=WATCHDOG_S)
        if spec.name == "selector":
            spec.parameters.update(session_dir=str(session_dir))
    recorder = NodeSpec(name="recorder", command=["recorder"], package="s3_recorder",
                        parameters={"output": str(bag), "flush_period": 0.5})
    return [recorder, *specs]


def record_log(bag: Path, session_dir: Path, prompts=PROMPTS, n: int = 1) -> list:
    """Run the graph with the recorder, arm, execute ``prompts`` one after the other, stop.
    Returns the action results (a clip may end FAILED: on a loaded 2-core machine the
    real-time loop slips and the robot can fall; the replay must show that too)."""
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from s3_msgs.action import ExecutePrompt
    from s3_msgs.msg import BridgeState, PromptRequest
    from s3_msgs.srv import SetArmed

    from ros_graph import wait_for

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST)
    out = io.StringIO()
    launcher = Launcher(graph_specs(bag, session_dir), out=out)
    assert launcher.start() is None, out.getvalue()[-6000:]
    rclpy.init()
    node = rclpy.create_node("replay_log_client")
    results = []
    try:
        states: list = []
        node.create_subscription(BridgeState, "/s3/bridge/state", states.append, latched)
        action = ActionClient(node, ExecutePrompt, "/s3/execute")
        arm = node.create_client(SetArmed, "/s3/bridge/arm")
        assert action.wait_for_server(timeout_sec=30), out.getvalue()[-6000:]
        assert arm.wait_for_service(timeout_sec=30)
        wait_for(node, lambda: states, 30)
        future = arm.call_async(SetArmed.Request(arm=True))
        wait_for(node, future.done, 30)
        assert future.result().success, future.result().message
        wait_for(node, lambda: states[-1].state == BridgeState.ARMED, 30)
        handles = []
        for request_id, text in prompts:
            goal = ExecutePrompt.Goal(request=PromptRequest(
                request_id=request_id, text=text, num_candidates=n, execute=True))
            sent = action.send_goal_async(goal)
            wait_for(node, sent.done, 30)
            assert sent.result().accepted, request_id
            handles.append(sent.result())
        for handle in handles:
            future = handle.get_result_async()
            wait_for(node, future.done, 240)
            results.append(future.result().result)
        # The recorder lags the 500 Hz topics on this loaded machine: give it time to take
        # the last LowStates before it is stopped.
        time.sleep(3.0)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        launcher.stop()
    return results


# ---------------------------------------------------------------- pure: alignment and metrics
def _payload(tick: int) -> bytes:
    return f"command {tick}".encode()


def test_policy_ticks_are_payload_changes_not_repeats_nor_step_limit_continuations():
    ms = 1_000_000
    times = np.array([0, 2, 4, 20, 22, 24, 26, 40, 42, 43, 60]) * ms
    payloads = [_payload(0), _payload(0), _payload(0),   # tick 0, held
                _payload(1), _payload(11), _payload(1),  # tick 1, a continuation, then back?
                _payload(1), _payload(2), _payload(2), _payload(3), _payload(4)]
    # 22 ms: only the targets moved (the step limit), 43 ms: a new command 3 ms after a tick.
    new_command = lambda i, j: (i, j) == (8, 9)  # noqa: E731
    ticks = align.policy_ticks(times, payloads, new_command)
    assert list(times[ticks] // ms) == [0, 20, 40, 43, 60]
    assert list(times[align.policy_ticks(times, payloads)] // ms) == [0, 20, 40, 60]


def test_align_clip_starts_at_the_tick_sent_before_executing_and_takes_the_state_before_each():
    ms = 1_000_000
    tick_ms = np.array([0, 20, 40, 61, 80, 100, 120])  # 61: a late tick, the grid would drift
    cmd_ns = np.repeat(tick_ms, 3) * ms + np.tile([0, 2, 4], tick_ms.size) * ms
    payloads = [_payload(int(t)) for t in np.repeat(tick_ms, 3)]
    state_ns = np.arange(-10, 140, 2) * ms + 500_000  # 500 Hz, half a period off the commands
    # EXECUTING is published just after the LowCmd of the tick at 40 ms (frame 0).
    a = align.align_clip(40 * ms + 300_000, 125 * ms, num_frames=3, fps=50.0, lowcmd_ns=cmd_ns,
                         lowcmd_payloads=payloads, lowstate_ns=state_ns)
    assert a.rule == "lowcmd ticks" and a.frames_found == 3
    assert list(a.tick_ns // ms) == [40, 61, 80]
    assert list(state_ns[a.state_index] // ms) == [38, 60, 78]
    # No LowCmd recorded: a 50 Hz grid from EXECUTING, cut at the clip's end.
    g = align.align_clip(40 * ms, 85 * ms, num_frames=5, fps=50.0, lowcmd_ns=np.zeros(0, int),
                         lowcmd_payloads=[], lowstate_ns=state_ns)
    assert g.rule.startswith("50 Hz grid") and list(g.tick_ns // ms) == [40, 60, 80]


def test_executed_metrics_measure_what_criteria_measures():
    rng = np.random.default_rng(3)
    from s3.robot_reference import RobotReference, joint_velocities
    q_clip = g1_spec.DEFAULT_STANCE + 0.2 * np.sin(np.linspace(0, 3, 60))[:, None]
    clip = RobotReference(joint_pos=q_clip, joint_vel=joint_velocities(q_clip, 50.0),
                          base_pos=np.tile([0.0, 0.0, 0.75], (60, 1)),
                          base_quat=np.tile([1.0, 0, 0, 0], (60, 1)), fps=50.0)
    from s3.g1_model import load_g1
    tl = with_stance_blends(clip, load_g1(), 0.4, 0.3)
    ref = tl.reference
    t = ref.num_frames
    q = ref.joint_pos + rng.normal(scale=0.03, size=(t, 29))
    angle = rng.uniform(0, 0.1, size=t)
    quat = np.stack([np.cos(angle / 2), np.sin(angle / 2), np.zeros(t), np.zeros(t)], axis=1)
    verdict = criteria.evaluate(sim_height=ref.base_pos[:, 2], sim_quat=quat, sim_q=q,
                                ref_height=ref.base_pos[:, 2], ref_quat=ref.base_quat,
                                ref_q=ref.joint_pos, ref_qdot=ref.joint_vel, phase=tl.phase,
                                fps=50.0)
    m = align.executed_metrics(q, quat, ref.joint_pos, tl.phase)
    assert m.tracking_error == pytest.approx(verdict.tracking_error, abs=1e-12)
    assert m.max_tilt == pytest.approx(verdict.max_tilt, abs=1e-12)
    assert m.frame_error.shape == (t,)
    # Cut short inside the blend in: measured over what ran, as criteria does.
    short = align.executed_metrics(q[:5], quat[:5], ref.joint_pos, tl.phase)
    assert short.tracking_error == pytest.approx(np.abs(q[:5] - ref.joint_pos[:5]).mean())
    with pytest.raises(ValueError, match="no executed frame"):
        align.executed_metrics(q[:0], quat[:0], ref.joint_pos, tl.phase)


def test_labels_from_csv_and_yaml_and_a_bad_value_is_named(tmp_path):
    from s3.replay.report import LabelsError, read_labels
    csv_file = tmp_path / "labels.csv"
    csv_file.write_text("request_id,unstable\nrp_wave,false\nrp_arms, TRUE\n# note\n")
    assert read_labels(csv_file) == {"rp_wave": False, "rp_arms": True}
    yaml_file = tmp_path / "labels.yaml"
    yaml_file.write_text("rp_wave: no\nrp_arms: true\n")
    assert read_labels(yaml_file) == {"rp_wave": False, "rp_arms": True}
    bad = tmp_path / "bad.csv"
    bad.write_text("rp_wave,maybe\n")
    with pytest.raises(LabelsError, match="maybe"):
        read_labels(bad)
    with pytest.raises(LabelsError, match="cannot read"):
        read_labels(tmp_path / "absent.csv")


def test_replay_command_refuses_bad_arguments(tmp_path, capsys):
    from s3.replay import command
    assert command.run([]) == 2 and "LOG is missing" in capsys.readouterr().out
    assert command.run(["a", "b"]) == 2 and "one LOG only" in capsys.readouterr().out
    assert command.run(["a", "--bogus"]) == 2 and "unknown option" in capsys.readouterr().out
    assert command.run([str(tmp_path / "none")]) == 2
    assert "does not exist" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert command.run([str(empty)]) == 1 and "no .mcap" in capsys.readouterr().out


# ---------------------------------------------------------------- a log of the simulated G1
@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    pytest.importorskip("rclpy")
    root = tmp_path_factory.mktemp("replay")
    bag = root / "bag"
    results = record_log(bag, root / "session")
    return bag, {r.request_id: r for r in results}


def test_replay_of_a_simulated_g1_log(sim_log, tmp_path, capsys):
    from s3.replay import command
    from s3.replay.report import replay, write_report
    from s3.stats import auroc
    bag, results = sim_log
    labels = tmp_path / "labels.csv"
    labels.write_text("request_id,unstable\nrp_wave,false\nrp_arms,true\n")
    result = replay(bag, {"rp_wave": False, "rp_arms": True})
    replayed = [c.request_id for c in result.clips]
    assert replayed, f"nothing executed: {[r.message for r in results.values()]}"
    # A clip that fell leaves the bridge damped: the next one never executes (FAILED, no clip).
    assert replayed and replayed == [rid for rid, _ in PROMPTS][:len(replayed)]
    assert all(r.state == 11 for rid, r in results.items() if rid not in replayed)
    done = 0
    for c in result.clips:
        res = results[c.request_id]
        sel = res.selection
        expected_state = {10: "DONE", 11: "FAILED", 12: "CANCELLED"}[res.state]
        assert c.state == expected_state and c.executed is not None, (c.state, c.problem,
                                                                      res.message)
        assert c.stale_frames < 0.2 * c.phase.size, c.problem  # the log lost few LowStates
        assert (c.candidate_index, c.retargeter) == (sel.chosen_index, sel.chosen_retargeter)
        chosen = [o for o in sel.outcomes if o.candidate_index == sel.chosen_index
                  and o.retargeter == sel.chosen_retargeter][0]
        assert c.sim_tracking_error == pytest.approx(chosen.tracking_error)
        assert c.sim_max_tilt == pytest.approx(chosen.max_tilt)
        assert c.alignment.rule.startswith("lowcmd ticks")
        e_sim, e_exec = c.sim_tracking_error, c.exec_tracking_error
        print(f"{c.request_id} {c.state}: sim e {e_sim:.4f} executed e {e_exec:.4f}, sim tilt "
              f"{math.degrees(c.sim_max_tilt):.2f} executed tilt "
              f"{math.degrees(c.exec_max_tilt):.2f} deg, frames {c.alignment.frames_found}/"
              f"{c.alignment.num_frames}, robot ms/frame {c.robot_ms_per_frame():.1f}")
        if c.state != "DONE":  # fell: the replay measures what ran, which tilted
            assert c.alignment.frames_found < c.alignment.num_frames
            assert c.exec_max_tilt > c.sim_max_tilt
            continue
        done += 1
        assert c.alignment.frames_found == c.alignment.num_frames == c.phase.size
        # The robot tracked the clip: executed e is of the verifier's order, not identical (it
        # starts from where arming or the last clip left it, on a loaded real-time machine).
        assert 0.3 * e_sim < e_exec < 4.0 * e_sim and abs(e_exec - e_sim) > 1e-5
        assert e_exec < criteria.TRACK_JOINT_ERROR and c.exec_max_tilt < np.radians(20.0)
    assert done, "no clip executed to its end (the machine too loaded for the real-time loop?)"
    n = len(result.clips)
    assert math.isnan(result.pearson.value) and result.pearson.n == n  # n/a below 3 clips
    if n == 2:
        assert result.auroc.value == pytest.approx(
            auroc([0, 1], [c.sim_max_tilt for c in result.clips]))
    else:
        assert math.isnan(result.auroc.value) and "both classes" in result.auroc.why
    report = write_report(result, tmp_path / "report")
    text = report.read_text()
    assert "| rp_wave |" in text and f"n/a (n = {n}" in text and "AUROC" in text
    for png in ("sim_vs_executed.png", "joint_error.png"):
        assert (tmp_path / "report" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The command on the same log, with the labels file.
    assert command.run([str(bag), "--labels", str(labels), "--out", str(tmp_path / "cli")]) == 0
    out = capsys.readouterr().out
    assert "rp_arms" in out and "Pearson r" in out and "AUROC" in out
    assert (tmp_path / "cli" / "replay.md").is_file()
