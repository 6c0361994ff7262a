"""Export a session's selected clips as SONIC deployment reference motions (CSV folders).

SONIC's C++ deployment (``gear_sonic_deploy``, its ``MotionDataReader``) plays reference
motions from a folder with one sub-folder per clip (research/sonic.md section 5.3 and SONIC's
``docs/source/references/motion_reference.md``). Per clip this writes:

- ``joint_pos.csv``: header ``joint_0,...,joint_28``, then T rows of absolute joint angles
  (rad) in IsaacLab order, one row per 50 Hz frame;
- ``joint_vel.csv``: header ``joint_vel_0,...,joint_vel_28``, T rows (rad/s), IsaacLab order;
- ``body_pos.csv``: header ``body_0_x,body_0_y,body_0_z``, T rows, pelvis position (m, world);
- ``body_quat.csv``: header ``body_0_w,body_0_x,body_0_y,body_0_z``, T rows, pelvis
  orientation (w, x, y, z, world);
- ``metadata.txt``: ``Body part indexes:`` then ``[0]`` (root-only: the one body is the
  pelvis, IsaacLab body 0) and the total timesteps;
- ``info.txt``: a human-readable summary (not read by SONIC): source, verdict, timeline, the
  IsaacLab joint order, value ranges.

The rows are the executed timeline, stance blends included: exactly what the verifier rolled
out and the bridge would stream (:func:`s3.stance_blend.with_stance_blends` on the G1 model,
soles on the floor through the blends), so T = blend-in + clip + blend-out frames.

Every clip is re-screened at export (:func:`refusal_reason`): a rollout error, gate REJECT,
the export floor not met, a reference that is not 50 Hz, differs from the one verified (hash),
or leaves the joint limits, or a duplicate of a clip already exported is refused with the
reason. The rest are ordered lowest risk first (:func:`risk_key`: gate level, then tracking
error e) and the first ``max_clips`` (8) are written. ``manifest.json`` and ``manifest.md`` in
the export folder list the exported clips with their outcomes and the refused ones with reasons.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from s3 import criteria, g1_spec
from s3.errors import S3Error
from s3.g1_model import G1Model, load_g1
from s3.robot_reference import reference_hash
from s3.session_log import (SessionClip, SkippedClip, json_safe, outcome_to_json,
                            read_session_contents, safe_name)
from s3.stance_blend import (BLEND_IN_SECONDS, BLEND_OUT_SECONDS, ExecutedTimeline,
                             with_stance_blends)

MAX_CLIPS = 8
"""Clips per exported session (the issue's 'up to 8')."""
SONIC_FPS = 50.0
"""Frame rate of SONIC's reference CSVs (its control loop rate)."""
JOINT_LIMIT_TOLERANCE = 1e-4
"""rad: a reference joint this far outside ``g1_spec`` limits is refused (retargeters clip)."""

JOINT_POS_HEADER = tuple(f"joint_{i}" for i in range(g1_spec.NUM_JOINTS))
JOINT_VEL_HEADER = tuple(f"joint_vel_{i}" for i in range(g1_spec.NUM_JOINTS))
BODY_POS_HEADER = ("body_0_x", "body_0_y", "body_0_z")
BODY_QUAT_HEADER = ("body_0_w", "body_0_x", "body_0_y", "body_0_z")
BODY_PART_INDEXES = (0,)
"""IsaacLab body index of each column group of body_pos/body_quat: only the pelvis (root)."""
ISAACLAB_JOINT_NAMES = tuple(g1_spec.JOINT_NAMES[i] for i in g1_spec.MUJOCO_TO_ISAACLAB)
"""Joint names in IsaacLab order: column i of joint_pos.csv is this joint."""
CSV_FORMAT = "%.8f"
MANIFEST_JSON = "manifest.json"
MANIFEST_MD = "manifest.md"
RISK_ORDER = ("gate level (PASS < CAUTION), then tracking error e (rad, lower first), "
              "then order of selection")


class ExportError(S3Error):
    """Nothing can be exported, or the export folder cannot be written; the message says why."""


@dataclass
class ExportedClip:
    """One clip written: its folder name, the session clip, and its timeline's frame counts."""

    rank: int
    folder: str
    clip: SessionClip
    blend_in_frames: int
    clip_frames: int
    blend_out_frames: int

    @property
    def frames(self) -> int:
        return self.blend_in_frames + self.clip_frames + self.blend_out_frames


@dataclass
class RefusedClip:
    """A session folder not exported: the folder, the clip if it could be read, and why."""

    clip_dir: Path
    reason: str
    clip: SessionClip | None = None


@dataclass
class ExportResult:
    """What :func:`export_session` wrote to ``out_dir``.

    refused: clips the re-screening refused and folders that could not be read.
    left_out: acceptable clips beyond ``max_clips`` (lower-risk clips filled the export).
    """

    out_dir: Path
    session_dir: Path
    standing_height: float
    exported: list[ExportedClip] = field(default_factory=list)
    refused: list[RefusedClip] = field(default_factory=list)
    left_out: list[SessionClip] = field(default_factory=list)


def risk_key(clip: SessionClip) -> tuple[int, int, float, int]:
    """Sort key, lowest risk first: gate level, then tracking error e (a NaN e last), then the
    order of selection. The gate says whether the clip is safe to run at all; e says how
    closely the policy followed it in simulation, so how much the real robot may deviate."""
    e = clip.outcome.tracking_error
    nan = not math.isfinite(e)
    return (int(clip.outcome.gate), int(nan), 0.0 if nan else float(e), clip.index)


def refusal_reason(clip: SessionClip) -> str:
    """Why ``clip`` may not be exported ('' if it may): the gate re-applied at export."""
    o, ref = clip.outcome, clip.reference
    if o.error:
        return f"rollout failed: {o.error}"
    if o.gate == criteria.REJECT:
        return f"gate REJECT: {o.failure_reason or 'rejected by the verifier'}"
    if not o.above_export_floor:
        low = (f"the simulated pelvis went down to {o.min_pelvis_height:.3f} m"
               if math.isfinite(o.min_pelvis_height) else "its outcome is not above the floor")
        return f"below the export floor: {low}, the floor is {criteria.EXPORT_FLOOR:.2f} m"
    if abs(ref.fps - SONIC_FPS) > 1e-9:
        return f"reference at {ref.fps:g} fps, SONIC reference motions are {SONIC_FPS:g} Hz"
    if not o.reference_hash:
        return ("the outcome names no reference hash, so the stored reference is not known "
                "to be the verified one")
    if reference_hash(ref) != o.reference_hash:
        return "the stored reference differs from the one verified (reference hash mismatch)"
    below = ref.joint_pos < g1_spec.JOINT_LOWER - JOINT_LIMIT_TOLERANCE
    above = ref.joint_pos > g1_spec.JOINT_UPPER + JOINT_LIMIT_TOLERANCE
    if below.any() or above.any():
        j = int(np.flatnonzero((below | above).any(axis=0))[0])
        return f"joint {g1_spec.JOINT_NAMES[j]} leaves its limits in the reference"
    return ""


def to_sonic_arrays(timeline: ExecutedTimeline) -> dict[str, np.ndarray]:
    """The CSV tables of a timeline: file name -> (T, columns) array, joints in IsaacLab order."""
    ref = timeline.reference
    return {
        "joint_pos.csv": g1_spec.to_isaaclab(ref.joint_pos),
        "joint_vel.csv": g1_spec.to_isaaclab(ref.joint_vel),
        "body_pos.csv": np.asarray(ref.base_pos),
        "body_quat.csv": np.asarray(ref.base_quat),
    }


_HEADERS = {"joint_pos.csv": JOINT_POS_HEADER, "joint_vel.csv": JOINT_VEL_HEADER,
            "body_pos.csv": BODY_POS_HEADER, "body_quat.csv": BODY_QUAT_HEADER}


def _phase_counts(timeline: ExecutedTimeline) -> tuple[int, int, int]:
    return tuple(int((timeline.phase == k).sum()) for k in range(3))  # type: ignore[return-value]


def _metadata_text(name: str, frames: int) -> str:
    indexes = " ".join(str(i) for i in BODY_PART_INDEXES)
    return (f"Metadata for: {name}\n{'=' * 30}\n\nBody part indexes:\n[{indexes}]\n\n"
            f"Total timesteps: {frames}\n")


def _info_text(name: str, clip: SessionClip, timeline: ExecutedTimeline,
               tables: dict[str, np.ndarray], standing_height: float) -> str:
    o = clip.outcome
    n_in, n_clip, n_out = _phase_counts(timeline)
    lines = [
        f"S3 export of one verified clip as a SONIC reference motion: {name}",
        "",
        f"prompt: {clip.prompt}",
        f"request id: {clip.request_id}, candidate {o.candidate_index}, retargeter {o.retargeter}",
        f"session clip: {clip.clip_dir.name} (written {clip.written_at})",
        f"verdict: gate {o.gate_name}, tracking error e = {o.tracking_error:.4f} rad, lowest "
        f"simulated pelvis {o.min_pelvis_height:.3f} m (export floor "
        f"{criteria.EXPORT_FLOOR:.2f} m), tracked {o.tracked}",
        f"verified under policy '{o.policy}'"
        + ("" if o.policy_is_deployment else " (not the deployment policy)"),
        f"reference hash: {o.reference_hash}",
        f"executed on the robot: {clip.executed}"
        + (f", result {clip.execution_state}: {clip.execution_message}"
           if clip.execution_state else ""),
        "",
        f"timeline at {SONIC_FPS:g} Hz, {n_in + n_clip + n_out} frames: blend in {n_in} frames "
        f"(rows 0-{n_in - 1}, {BLEND_IN_SECONDS:g} s cosine from the default stance at pelvis "
        f"height {standing_height:.3f} m), clip {n_clip} frames (rows {n_in}-{n_in + n_clip - 1}), "
        f"blend out {n_out} frames ({BLEND_OUT_SECONDS:g} s back to the default stance)",
        "",
        "files (each with one header row):",
    ]
    units = {"joint_pos.csv": "rad, absolute, IsaacLab joint order",
             "joint_vel.csv": "rad/s, IsaacLab joint order",
             "body_pos.csv": "m, pelvis position, world frame",
             "body_quat.csv": "pelvis orientation w, x, y, z, world frame"}
    for fname, arr in tables.items():
        lines.append(f"  {fname}: shape {arr.shape}, float, {units[fname]}, "
                     f"min {arr.min():.4f}, max {arr.max():.4f}")
    lines.append("  metadata.txt: body part indexes [0] (root-only: the pelvis)")
    lines += ["", "IsaacLab joint order (column i of joint_pos.csv / joint_vel.csv):"]
    lines += [f"  {i:2d} {n}" for i, n in enumerate(ISAACLAB_JOINT_NAMES)]
    return "\n".join(lines) + "\n"


def write_sonic_clip(folder: Path, name: str, clip: SessionClip, timeline: ExecutedTimeline,
                     standing_height: float) -> None:
    """Write one clip's SONIC reference folder (CSV tables, metadata.txt, info.txt)."""
    folder.mkdir(parents=True)
    tables = to_sonic_arrays(timeline)
    for fname, arr in tables.items():
        with open(folder / fname, "w", encoding="ascii", newline="\n") as fh:
            np.savetxt(fh, arr, delimiter=",", fmt=CSV_FORMAT, header=",".join(_HEADERS[fname]),
                       comments="")
    frames = timeline.reference.num_frames
    (folder / "metadata.txt").write_text(_metadata_text(name, frames), encoding="ascii")
    (folder / "info.txt").write_text(_info_text(name, clip, timeline, tables, standing_height),
                                     encoding="utf-8")


def _clip_entry(clip: SessionClip) -> dict:
    return {"session_clip": clip.clip_dir.name, "request_id": clip.request_id,
            "prompt": clip.prompt, "executed": clip.executed,
            "execution_state": clip.execution_state, "execution_message": clip.execution_message,
            "outcome": outcome_to_json(clip.outcome)}


def manifest_data(result: ExportResult, max_clips: int) -> dict:
    """The content of manifest.json (NaN as null)."""
    exported = []
    for ex in result.exported:
        entry = {"rank": ex.rank, "folder": ex.folder, "frames": ex.frames,
                 "blend_in_frames": ex.blend_in_frames, "clip_frames": ex.clip_frames,
                 "blend_out_frames": ex.blend_out_frames, "duration_s": ex.frames / SONIC_FPS}
        exported.append({**entry, **_clip_entry(ex.clip)})
    refused = [{"session_clip": r.clip_dir.name, "reason": r.reason,
                **({k: v for k, v in _clip_entry(r.clip).items() if k != "session_clip"}
                   if r.clip else {})} for r in result.refused]
    return {
        "format": "SONIC deployment reference motions: one folder per clip, 50 Hz CSV with a "
                  "header row, joints in IsaacLab order, root-only bodies (pelvis)",
        "session": str(result.session_dir),
        "written_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "fps": SONIC_FPS,
        "standing_height": result.standing_height,
        "blend_in_seconds": BLEND_IN_SECONDS,
        "blend_out_seconds": BLEND_OUT_SECONDS,
        "export_floor": criteria.EXPORT_FLOOR,
        "max_clips": max_clips,
        "risk_order": RISK_ORDER,
        "isaaclab_joint_names": list(ISAACLAB_JOINT_NAMES),
        "exported": exported,
        "refused": refused,
        "left_out": [{**_clip_entry(c), "reason": f"beyond the first {max_clips} clips by risk"}
                     for c in result.left_out],
    }


def _fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "n/a"


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def manifest_markdown(result: ExportResult, max_clips: int) -> str:
    """The content of manifest.md: the same facts as manifest.json, for people."""
    lines = [f"# SONIC reference export of {result.session_dir.name}", "",
             f"Session: `{result.session_dir}`. {len(result.exported)} clip(s) exported, "
             f"{len(result.refused)} refused, {len(result.left_out)} left out (limit {max_clips}).",
             f"Format: one folder per clip, {SONIC_FPS:g} Hz CSV with a header row (joint_pos, "
             "joint_vel in IsaacLab order; body_pos, body_quat of the pelvis, wxyz), "
             "metadata.txt, info.txt. Each timeline includes the stance blends "
             f"({BLEND_IN_SECONDS:g} s in, {BLEND_OUT_SECONDS:g} s out, standing pelvis height "
             f"{result.standing_height:.3f} m).",
             f"Order: lowest risk first, by {RISK_ORDER}.", "", "## Exported", ""]
    if result.exported:
        lines += ["| # | folder | prompt | gate | e (rad) | min pelvis (m) | policy | frames "
                  "| executed |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for ex in result.exported:
            o, c = ex.clip.outcome, ex.clip
            policy = o.policy + ("" if o.policy_is_deployment else " (not deployment)")
            executed = (c.execution_state or "yes") if c.executed else "no (dry run)"
            lines.append(f"| {ex.rank} | {ex.folder} | {_cell(c.prompt)} | {o.gate_name} | "
                         f"{_fmt(o.tracking_error, 4)} | {_fmt(o.min_pelvis_height)} | "
                         f"{_cell(policy)} | {ex.frames} ({ex.blend_in_frames}+{ex.clip_frames}"
                         f"+{ex.blend_out_frames}) | {_cell(executed)} |")
    else:
        lines.append("None.")
    lines += ["", "## Refused", ""]
    if result.refused:
        lines += ["| session clip | prompt | reason |", "|---|---|---|"]
        for r in result.refused:
            lines.append(f"| {r.clip_dir.name} | {_cell(r.clip.prompt) if r.clip else ''} | "
                         f"{_cell(r.reason)} |")
    else:
        lines.append("None.")
    if result.left_out:
        lines += ["", f"## Left out (beyond {max_clips})", ""]
        lines += [f"- {c.clip_dir.name}: {_cell(c.prompt)} (gate {c.outcome.gate_name}, "
                  f"e {_fmt(c.outcome.tracking_error, 4)})" for c in result.left_out]
    return "\n".join(lines) + "\n"


def screen_session(clips: list[SessionClip], skipped: list[SkippedClip], max_clips: int
                   ) -> tuple[list[SessionClip], list[RefusedClip], list[SessionClip]]:
    """(to export in risk order, refused with reasons, left out beyond ``max_clips``)."""
    refused = [RefusedClip(s.clip_dir, f"unreadable clip folder: {s.reason}") for s in skipped]
    accepted: list[SessionClip] = []
    first_by_hash: dict[str, SessionClip] = {}
    for clip in sorted(clips, key=risk_key):
        reason = refusal_reason(clip)
        if not reason and clip.outcome.reference_hash in first_by_hash:
            first = first_by_hash[clip.outcome.reference_hash]
            reason = f"same reference as {first.clip_dir.name}, exported once"
        if reason:
            refused.append(RefusedClip(clip.clip_dir, reason, clip))
            continue
        first_by_hash[clip.outcome.reference_hash] = clip
        accepted.append(clip)
    refused.sort(key=lambda r: r.clip_dir.name)  # listed in session order
    return accepted[:max_clips], refused, accepted[max_clips:]


def _clip_folder_name(rank: int, clip: SessionClip) -> str:
    return f"{rank:02d}_{safe_name(clip.prompt or clip.request_id, 48)}"


def _install(tmp: Path, out_dir: Path) -> None:
    """Move the finished export ``tmp`` to ``out_dir``, replacing an earlier S3 export there."""
    if out_dir.exists():
        if not out_dir.is_dir():
            raise ExportError(f"{out_dir} exists and is not a folder")
        entries = list(out_dir.iterdir())
        if entries and not (out_dir / MANIFEST_JSON).is_file():
            raise ExportError(f"{out_dir} exists and is not an S3 export (no {MANIFEST_JSON}); "
                              "choose another --out or empty it")
        old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
        os.rename(out_dir, old)
        os.rename(tmp, out_dir)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, out_dir)


def export_session(session_dir: Path, out_dir: Path, *, max_clips: int = MAX_CLIPS,
                   g1: G1Model | None = None) -> ExportResult:
    """Export up to ``max_clips`` clips of ``session_dir`` to ``out_dir`` (see the module doc).

    ``g1``: the robot model the blends are computed on (the verifier's); None loads the default
    one (:func:`s3.g1_model.load_g1`) once. The export is built under a hidden name beside
    ``out_dir`` and renamed into place; an earlier S3 export in ``out_dir`` is replaced.

    Raises:
        ExportError: ``max_clips`` < 1, the session has no clip folders, or every clip was
            refused (the message lists each with its reason), or ``out_dir`` holds other files.
        SessionLogError: ``session_dir`` does not exist.
    """
    if max_clips < 1:
        raise ExportError(f"--max must be at least 1, got {max_clips}")
    session_dir, out_dir = Path(session_dir), Path(out_dir)
    contents = read_session_contents(session_dir)
    if not contents.clips and not contents.skipped:
        raise ExportError(f"session {session_dir} holds no clips")
    chosen, refused, left_out = screen_session(contents.clips, contents.skipped, max_clips)
    if not chosen:
        reasons = "; ".join(f"{r.clip_dir.name}: {r.reason}" for r in refused)
        raise ExportError(f"every clip of session {session_dir} was refused, nothing exported "
                          f"({reasons})")
    if g1 is None:
        g1 = load_g1()
    result = ExportResult(out_dir=out_dir, session_dir=session_dir,
                          standing_height=float(g1.nominal_pelvis_height), refused=refused,
                          left_out=left_out)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.writing-", dir=out_dir.parent))
    try:
        for rank, clip in enumerate(chosen, start=1):
            timeline = with_stance_blends(clip.reference, g1, BLEND_IN_SECONDS,
                                          BLEND_OUT_SECONDS)
            name = _clip_folder_name(rank, clip)
            write_sonic_clip(tmp / name, name, clip, timeline, result.standing_height)
            result.exported.append(ExportedClip(rank, name, clip, *_phase_counts(timeline)))
        (tmp / MANIFEST_JSON).write_text(
            json.dumps(json_safe(manifest_data(result, max_clips)), indent=2,
                       allow_nan=False) + "\n", encoding="utf-8")
        (tmp / MANIFEST_MD).write_text(manifest_markdown(result, max_clips), encoding="utf-8")
        _install(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result


def newest_session(sessions_root: Path) -> Path:
    """The most recently modified session folder under ``sessions_root``.

    Raises:
        ExportError: there is no such folder or it holds no session.
    """
    if not sessions_root.is_dir():
        raise ExportError(f"no sessions: {sessions_root} does not exist (the selector writes "
                          "sessions there; or name a session folder)")
    sessions = [p for p in sessions_root.iterdir() if p.is_dir() and not p.name.startswith(".")]
    if not sessions:
        raise ExportError(f"no sessions in {sessions_root}")
    return max(sessions, key=lambda p: (p.stat().st_mtime, p.name))
