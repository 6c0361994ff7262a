"""SONIC reference export: CSV layout (IsaacLab order, headers, 50 Hz with blends), ordering by
risk, re-screening by the gate, the limit of 8, and ``./s3 export`` end to end."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from conftest import ROOT
from s3 import criteria, g1_spec
from s3.outcome import Outcome
from s3.robot_reference import RobotReference, joint_velocities, reference_hash
from s3.session_log import write_selected_clip
from s3.sonic_export import (ExportError, export_session, newest_session, risk_key,
                             to_sonic_arrays)
from s3.stance_blend import (BLEND_IN_SECONDS, BLEND_OUT_SECONDS, ExecutedTimeline,
                             with_stance_blends)

# The G1's joints in IsaacLab (breadth-first) order, written out independently of g1_spec.
ISAACLAB_NAMES = (
    "left_hip_pitch", "right_hip_pitch", "waist_yaw", "left_hip_roll", "right_hip_roll",
    "waist_roll", "left_hip_yaw", "right_hip_yaw", "waist_pitch", "left_knee", "right_knee",
    "left_shoulder_pitch", "right_shoulder_pitch", "left_ankle_pitch", "right_ankle_pitch",
    "left_shoulder_roll", "right_shoulder_roll", "left_ankle_roll", "right_ankle_roll",
    "left_shoulder_yaw", "right_shoulder_yaw", "left_elbow", "right_elbow", "left_wrist_roll",
    "right_wrist_roll", "left_wrist_pitch", "right_wrist_pitch", "left_wrist_yaw",
    "right_wrist_yaw")
BLEND_IN_FRAMES = int(round(BLEND_IN_SECONDS * 50)) + 1   # blend frames plus the standing frame
BLEND_OUT_FRAMES = int(round(BLEND_OUT_SECONDS * 50)) + 1


@pytest.fixture(scope="module")
def g1():
    from s3.g1_model import load_g1
    return load_g1()


def make_reference(frames: int = 40, moving_joint: int | None = None, seed: int = 0
                   ) -> RobotReference:
    """Default stance with one MuJoCo joint swinging (or small noise everywhere if None)."""
    q = np.tile(g1_spec.DEFAULT_STANCE, (frames, 1))
    t = np.arange(frames) / 50.0
    if moving_joint is None:
        q = q + 0.02 * np.random.default_rng(seed).standard_normal(q.shape)
    else:
        q[:, moving_joint] += 0.1 * np.sin(2 * np.pi * t)
    pos = np.column_stack([0.3 * t, np.zeros(frames), np.full(frames, 0.77)])
    yaw = 0.2 * t
    quat = np.column_stack([np.cos(yaw / 2), np.zeros(frames), np.zeros(frames), np.sin(yaw / 2)])
    return RobotReference(q, joint_velocities(q, 50.0), pos, quat)


def add_clip(session, request_id, *, ref=None, prompt="a person waves", seed=0, **fields):
    ref = ref if ref is not None else make_reference(seed=seed)
    values = dict(request_id=request_id, candidate_index=0, retargeter="direction",
                  gate=criteria.PASS, upright=True, tracked=True, tracking_error=0.1,
                  min_pelvis_height=0.7, above_export_floor=True, policy="wbc",
                  reference_hash=reference_hash(ref))
    values.update(fields)
    return write_selected_clip(session, request_id=request_id, prompt=prompt,
                               outcome=Outcome(**values), reference=ref, executed=False,
                               selection_summary={})


def read_csv(path):
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_isaaclab_names_match_g1_spec_order():
    from s3.sonic_export import ISAACLAB_JOINT_NAMES
    assert tuple(n.removesuffix("_joint") for n in ISAACLAB_JOINT_NAMES) == ISAACLAB_NAMES


@pytest.mark.parametrize("name", ["left_hip_pitch", "waist_yaw", "left_knee", "right_ankle_roll",
                                  "left_elbow", "right_wrist_yaw"])
def test_a_moving_joint_lands_in_its_isaaclab_column(name, g1):
    mujoco_index = g1_spec.JOINT_NAMES.index(f"{name}_joint")
    ref = make_reference(moving_joint=mujoco_index)
    tables = to_sonic_arrays(with_stance_blends(ref, g1))
    clip = slice(BLEND_IN_FRAMES, BLEND_IN_FRAMES + ref.num_frames)
    for fname in ("joint_pos.csv", "joint_vel.csv"):
        moving = np.flatnonzero(np.ptp(tables[fname][clip], axis=0) > 1e-9)
        assert moving.tolist() == [ISAACLAB_NAMES.index(name)], fname


def test_every_joint_maps_to_its_isaaclab_column():
    for mj, full_name in enumerate(g1_spec.JOINT_NAMES):
        q = np.zeros((2, 29))
        q[:, mj] = 1.0
        ref = RobotReference(q, q, np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))
        tables = to_sonic_arrays(ExecutedTimeline(ref, np.ones(2, dtype=np.int64)))
        assert np.flatnonzero(tables["joint_pos.csv"][0]).tolist() == [
            ISAACLAB_NAMES.index(full_name.removesuffix("_joint"))]


def test_csv_folder_headers_frames_and_content(tmp_path, g1):
    ref = make_reference(frames=40, moving_joint=18)
    add_clip(tmp_path / "session", "r1", ref=ref)
    result = export_session(tmp_path / "session", tmp_path / "export", g1=g1)
    [ex] = result.exported
    folder = tmp_path / "export" / ex.folder
    assert ex.folder == "01_a_person_waves"
    assert sorted(p.name for p in folder.iterdir()) == [
        "body_pos.csv", "body_quat.csv", "info.txt", "joint_pos.csv", "joint_vel.csv",
        "metadata.txt"]
    frames = BLEND_IN_FRAMES + 40 + BLEND_OUT_FRAMES
    assert (ex.blend_in_frames, ex.clip_frames, ex.blend_out_frames) == (
        BLEND_IN_FRAMES, 40, BLEND_OUT_FRAMES) and ex.frames == frames == 292
    headers = {
        "joint_pos.csv": [f"joint_{i}" for i in range(29)],
        "joint_vel.csv": [f"joint_vel_{i}" for i in range(29)],
        "body_pos.csv": ["body_0_x", "body_0_y", "body_0_z"],
        "body_quat.csv": ["body_0_w", "body_0_x", "body_0_y", "body_0_z"],
    }
    tables = {}
    for fname, header in headers.items():
        got_header, rows = read_csv(folder / fname)
        assert got_header == header, fname
        assert rows.shape == (frames, len(header)), fname
        tables[fname] = rows
    # Row 0 is the default stance standing at the clip's start; the clip rows are the reference.
    stance = g1_spec.to_isaaclab(g1_spec.DEFAULT_STANCE)
    np.testing.assert_allclose(tables["joint_pos.csv"][0], stance, atol=1e-8)
    assert tables["body_pos.csv"][0, 2] == pytest.approx(g1.nominal_pelvis_height)
    clip = slice(BLEND_IN_FRAMES, BLEND_IN_FRAMES + 40)
    np.testing.assert_allclose(tables["joint_pos.csv"][clip], g1_spec.to_isaaclab(ref.joint_pos),
                               atol=1e-8)
    np.testing.assert_allclose(tables["body_quat.csv"][clip], ref.base_quat, atol=1e-8)
    np.testing.assert_allclose(tables["body_pos.csv"][clip], ref.base_pos, atol=1e-8)
    np.testing.assert_allclose(tables["joint_pos.csv"][-1], stance, atol=1e-8)
    metadata = (folder / "metadata.txt").read_text().splitlines()
    i = metadata.index("Body part indexes:")
    assert metadata[i + 1] == "[0]"
    assert f"Total timesteps: {frames}" in metadata
    info = (folder / "info.txt").read_text()
    assert "IsaacLab joint order" in info and " 21 left_elbow_joint" in info


def test_clips_are_ordered_by_gate_then_tracking_error(tmp_path, g1):
    session = tmp_path / "s"
    add_clip(session, "caution_low_e", seed=1, gate=criteria.CAUTION, tracking_error=0.05)
    add_clip(session, "pass_high_e", seed=2, tracking_error=0.2)
    add_clip(session, "pass_low_e", seed=3, tracking_error=0.1)
    add_clip(session, "pass_nan_e", seed=4, tracking_error=float("nan"))
    result = export_session(session, tmp_path / "out", g1=g1)
    order = [ex.clip.request_id for ex in result.exported]
    assert order == ["pass_low_e", "pass_high_e", "pass_nan_e", "caution_low_e"]
    assert [ex.rank for ex in result.exported] == [1, 2, 3, 4]
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert [e["request_id"] for e in manifest["exported"]] == order
    assert manifest["exported"][2]["outcome"]["tracking_error"] is None
    assert sorted(p.name for p in (tmp_path / "out").iterdir())[:4] == [
        "01_a_person_waves", "02_a_person_waves", "03_a_person_waves", "04_a_person_waves"]
    assert risk_key(result.exported[0].clip) < risk_key(result.exported[-1].clip)


def test_refused_clips_are_listed_with_their_reasons(tmp_path, g1):
    session = tmp_path / "s"
    add_clip(session, "good", seed=1)
    add_clip(session, "rejected", seed=2, gate=criteria.REJECT, upright=False,
             fallen_reason="pelvis below 0.25 m", failed_part="clip")
    add_clip(session, "errored", seed=3, error="mujoco diverged")
    add_clip(session, "low", seed=4, above_export_floor=False, min_pelvis_height=0.42)
    forged = add_clip(session, "forged", seed=5)
    tampered = make_reference(seed=99)
    np.savez(forged / "reference.npz", joint_pos=tampered.joint_pos, joint_vel=tampered.joint_vel,
             base_pos=tampered.base_pos, base_quat=tampered.base_quat, fps=50.0)
    add_clip(session, "twice", seed=1)  # the same reference as "good"
    corrupt = add_clip(session, "corrupt", seed=6)
    (corrupt / "clip.json").write_text("{")
    result = export_session(session, tmp_path / "out", g1=g1)
    assert [ex.clip.request_id for ex in result.exported] == ["good"]
    reasons = {r.clip_dir.name: r.reason for r in result.refused}
    assert reasons["002_rejected"].startswith("gate REJECT: fell (pelvis below 0.25 m) in clip")
    assert reasons["003_errored"] == "rollout failed: mujoco diverged"
    assert reasons["004_low"].startswith("below the export floor: the simulated pelvis went down "
                                         "to 0.420 m, the floor is 0.50 m")
    assert "hash mismatch" in reasons["005_forged"]
    assert reasons["006_twice"] == "same reference as 001_good, exported once"
    assert reasons["007_corrupt"].startswith("unreadable clip folder: clip.json is not valid JSON")
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert {r["session_clip"]: r["reason"] for r in manifest["refused"]} == reasons
    md = (tmp_path / "out" / "manifest.md").read_text()
    for name, reason in reasons.items():
        assert f"| {name} |" in md and reason.split(":")[0] in md


def test_at_most_max_clips_lowest_risk_kept(tmp_path, g1):
    session = tmp_path / "s"
    for i in range(10):
        add_clip(session, f"r{i}", seed=i, tracking_error=0.3 - 0.01 * i)
    result = export_session(session, tmp_path / "out", g1=g1)
    assert len(result.exported) == 8
    assert [c.request_id for c in result.left_out] == ["r1", "r0"]  # the two highest e
    assert len([p for p in (tmp_path / "out").iterdir() if p.is_dir()]) == 8
    small = export_session(session, tmp_path / "out3", max_clips=3, g1=g1)
    assert [ex.clip.request_id for ex in small.exported] == ["r9", "r8", "r7"]
    with pytest.raises(ExportError, match="--max must be at least 1"):
        export_session(session, tmp_path / "out0", max_clips=0, g1=g1)


def test_nothing_to_export_is_an_error_naming_why(tmp_path, g1):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ExportError, match="holds no clips"):
        export_session(tmp_path / "empty", tmp_path / "out", g1=g1)
    add_clip(tmp_path / "bad", "r", gate=criteria.REJECT)
    with pytest.raises(ExportError, match="every clip .* was refused.*001_r: gate REJECT"):
        export_session(tmp_path / "bad", tmp_path / "out", g1=g1)
    assert not (tmp_path / "out").exists()


def test_export_replaces_an_earlier_export_but_not_other_files(tmp_path, g1):
    add_clip(tmp_path / "s", "r1")
    export_session(tmp_path / "s", tmp_path / "out", g1=g1)
    (tmp_path / "out" / "stale.txt").write_text("old")
    export_session(tmp_path / "s", tmp_path / "out", g1=g1)
    assert not (tmp_path / "out" / "stale.txt").exists()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(ExportError, match="not an S3 export"):
        export_session(tmp_path / "s", tmp_path / "mine", g1=g1)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_newest_session(tmp_path):
    with pytest.raises(ExportError, match="does not exist"):
        newest_session(tmp_path / "sessions")
    (tmp_path / "sessions").mkdir()
    with pytest.raises(ExportError, match="no sessions in"):
        newest_session(tmp_path / "sessions")
    import os
    for i, name in enumerate(["b", "a"]):
        (tmp_path / "sessions" / name).mkdir()
        os.utime(tmp_path / "sessions" / name, (1000 + i, 1000 + i))
    assert newest_session(tmp_path / "sessions").name == "a"


def run_s3(*args):
    return subprocess.run([str(ROOT / "s3"), *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_cli_export_end_to_end(tmp_path):
    session = tmp_path / "session_1"
    add_clip(session, "good", seed=1, tracking_error=0.2)
    add_clip(session, "better", seed=2, tracking_error=0.1, prompt="a person bows")
    add_clip(session, "low", seed=3, above_export_floor=False, min_pelvis_height=0.3)
    done = run_s3("export", session, "--out", tmp_path / "sonic", "--max", "8")
    assert done.returncode == 0, done.stderr
    assert "exported 2 clip(s)" in done.stdout
    assert "refused 003_low: below the export floor" in done.stdout
    out = tmp_path / "sonic"
    assert sorted(p.name for p in out.iterdir()) == [
        "01_a_person_bows", "02_a_person_waves", "manifest.json", "manifest.md"]
    manifest = json.loads((out / "manifest.json").read_text())
    from s3.g1_model import load_g1
    nominal = load_g1().nominal_pelvis_height
    assert manifest["standing_height"] == pytest.approx(nominal)
    _, body_pos = read_csv(out / "01_a_person_bows" / "body_pos.csv")
    assert body_pos[0, 2] == pytest.approx(nominal, abs=1e-7)
    assert body_pos.shape[0] == BLEND_IN_FRAMES + 40 + BLEND_OUT_FRAMES


def test_cli_export_errors(tmp_path):
    done = run_s3("export", tmp_path / "absent")
    assert done.returncode == 1 and "does not exist" in done.stderr
    (tmp_path / "empty").mkdir()
    done = run_s3("export", tmp_path / "empty", "--out", tmp_path / "o")
    assert done.returncode == 1 and "holds no clips" in done.stderr
    add_clip(tmp_path / "rej", "r", gate=criteria.REJECT)
    done = run_s3("export", tmp_path / "rej", "--out", tmp_path / "o")
    assert done.returncode == 1 and "every clip" in done.stderr and "gate REJECT" in done.stderr
    done = run_s3("export", "--max", "many")
    assert done.returncode == 2 and "--max needs a whole number" in done.stderr
    done = run_s3("export", "--bogus")
    assert done.returncode == 2 and "unknown option '--bogus'" in done.stderr
