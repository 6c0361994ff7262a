"""The whole-body controller's benchmark references (issue 6), shared by its benchmark and tests.

Upper-body and squat references are synthetic (default stance plus cosine profiles, base height
from forward kinematics so the soles stay on the floor); locomotion, bending and jumping come
from the procedural generator and the direction-matching retargeter, with walking re-timed to
a mean forward speed and cut to 5 s. All 50 Hz, deterministic.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from s3 import g1_spec
from s3.g1_model import G1Model
from s3.robot_reference import RobotReference, joint_velocities

FPS = 50.0
J = {n: i for i, n in enumerate(g1_spec.JOINT_NAMES)}


def smooth(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """0 -> 1 cosine ramp between t0 and t1."""
    u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def grounded(g1: G1Model, q: np.ndarray, quat: np.ndarray | None = None) -> RobotReference:
    """A reference from joint angles (T, 29): pelvis placed so the soles touch z = 0 and the feet
    stay centred on the origin."""
    t = q.shape[0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1)) if quat is None else quat
    m = g1.model
    d = mujoco.MjData(m)
    base = np.zeros((t, 3))
    for k in range(t):
        d.qpos[:] = 0.0
        d.qpos[3:7] = quat[k]
        d.qpos[g1.qpos_adr] = q[k]
        mujoco.mj_kinematics(m, d)
        low = min(d.geom_xpos[g][2] - m.geom_size[g][0] for s in g1.foot_geom_ids for g in s)
        feet = 0.5 * (d.xpos[g1.foot_ids[0]] + d.xpos[g1.foot_ids[1]])
        base[k] = (-feet[0], -feet[1], -low)
    return RobotReference(joint_pos=q, joint_vel=joint_velocities(q, FPS), base_pos=base,
                          base_quat=quat, retargeter="bench")


def standing(g1: G1Model, seconds: float = 10.0) -> RobotReference:
    n = int(seconds * FPS)
    return grounded(g1, np.tile(g1_spec.DEFAULT_STANCE, (n, 1)))


def wave(g1: G1Model, both: bool, seconds: float = 5.0) -> RobotReference:
    t = np.arange(int(seconds * FPS)) / FPS
    q = np.tile(g1_spec.DEFAULT_STANCE, (t.size, 1))
    up = smooth(t, 0.0, 1.0) * (1.0 - smooth(t, seconds - 1.0, seconds))
    osc = up * np.sin(2.0 * np.pi * 1.0 * np.clip(t - 1.0, 0.0, None))
    sides = [("right", -1.0)] + ([("left", 1.0)] if both else [])
    for side, sign in sides:
        q[:, J[f"{side}_shoulder_pitch_joint"]] += up * -1.2
        q[:, J[f"{side}_shoulder_roll_joint"]] += sign * up * 1.0
        q[:, J[f"{side}_elbow_joint"]] += -0.3 * up + 0.45 * osc
        q[:, J[f"{side}_wrist_roll_joint"]] += sign * 0.4 * osc
    return grounded(g1, q)


def overhead(g1: G1Model, seconds: float = 5.0) -> RobotReference:
    t = np.arange(int(seconds * FPS)) / FPS
    q = np.tile(g1_spec.DEFAULT_STANCE, (t.size, 1))
    up = smooth(t, 0.0, 1.5) * (1.0 - smooth(t, seconds - 1.5, seconds))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        q[:, J[f"{side}_shoulder_pitch_joint"]] += up * (-2.7 - 0.2)
        q[:, J[f"{side}_shoulder_roll_joint"]] += sign * up * -0.1
        q[:, J[f"{side}_elbow_joint"]] += up * -0.5
    return grounded(g1, q)


def squat(g1: G1Model, height: float = 0.45, seconds: float = 5.0) -> RobotReference:
    """Down to ``height`` m pelvis and back, feet flat, pelvis upright, torso leaning a little."""
    knee0 = g1_spec.DEFAULT_STANCE[J["left_knee_joint"]]
    hip0 = g1_spec.DEFAULT_STANCE[J["left_hip_pitch_joint"]]

    def pose(knee: float, lean: float) -> np.ndarray:
        q = g1_spec.DEFAULT_STANCE.copy()
        hip = hip0 * knee / knee0 - lean
        for side in ("left", "right"):
            q[J[f"{side}_knee_joint"]] = knee
            q[J[f"{side}_hip_pitch_joint"]] = hip
            q[J[f"{side}_ankle_pitch_joint"]] = -(knee + hip + lean)  # foot flat
        q[J["waist_pitch_joint"]] = 0.0
        return q

    lo, hi = knee0, 2.4
    for _ in range(30):  # knee angle whose grounded pelvis height is `height`
        mid = 0.5 * (lo + hi)
        lean_mid = 0.3 * (mid - knee0) / (2.0 - knee0)
        quat_mid = Rotation.from_euler("y", [[lean_mid]]).as_quat(scalar_first=True)
        z = grounded(g1, pose(mid, lean_mid)[None], quat_mid).base_pos[0, 2]
        lo, hi = (mid, hi) if z > height else (lo, mid)
    knee_deep = 0.5 * (lo + hi)
    t = np.arange(int(seconds * FPS)) / FPS
    w = smooth(t, 0.2, 2.2) * (1.0 - smooth(t, 2.8, 4.8))
    knees = knee0 + (knee_deep - knee0) * w
    lean = 0.3 * (knees - knee0) / (2.0 - knee0)
    q = np.stack([pose(k, l) for k, l in zip(knees, lean)])
    quat = Rotation.from_euler("y", lean[:, None]).as_quat(scalar_first=True)
    return grounded(g1, q, quat)


def generated(g1: G1Model, caption: str, seed: int = 0) -> RobotReference:
    """A procedural caption, retargeted by direction matching."""
    from s3.generation import make_backend
    from s3.retarget.direction_matching import DirectionMatchingRetargeter
    return DirectionMatchingRetargeter(g1).retarget(make_backend("procedural").generate(caption, seed))


def retimed(ref: RobotReference, speed: float, seconds: float = 5.0) -> RobotReference:
    """``ref`` resampled in time so its mean horizontal base speed is ``speed``, cut to ``seconds``."""
    dist = np.linalg.norm(ref.base_pos[-1, :2] - ref.base_pos[0, :2])
    v = dist / ref.duration
    factor = speed / max(v, 1e-6)          # > 1: play faster
    t_src = np.arange(ref.num_frames) / ref.fps
    n = int(min(seconds, ref.duration / factor) * ref.fps)
    t_new = np.minimum(np.arange(n) / ref.fps * factor, t_src[-1])
    q = np.stack([np.interp(t_new, t_src, ref.joint_pos[:, j]) for j in range(29)], axis=1)
    p = np.stack([np.interp(t_new, t_src, ref.base_pos[:, j]) for j in range(3)], axis=1)
    rq = Slerp(t_src, Rotation.from_quat(ref.base_quat, scalar_first=True))(t_new)
    return RobotReference(joint_pos=q, joint_vel=joint_velocities(q, ref.fps), base_pos=p,
                          base_quat=rq.as_quat(scalar_first=True), fps=ref.fps,
                          retargeter=ref.retargeter, note=f"retimed x{factor:.2f}")


def walk_at(g1: G1Model, speed: float, seconds: float = 5.0) -> RobotReference:
    """The procedural 12-step forward walk at a mean pelvis speed of ``speed`` m/s."""
    return retimed(generated(g1, "a person walks forward 12 steps", 0), speed, seconds)


def suite(g1: G1Model) -> list[tuple[str, RobotReference]]:
    return [
        ("standing 10 s", standing(g1)),
        ("wave one arm", wave(g1, both=False)),
        ("wave both arms", wave(g1, both=True)),
        ("arms overhead", overhead(g1)),
        ("squat to 0.45 m", squat(g1, 0.45)),
        ("bend to pick up", generated(g1, "a person bends down to pick something up", 0)),
        ("walk in place", generated(g1, "a person walks in place", 0)),
        ("walk fwd 0.3 m/s", walk_at(g1, 0.3)),
        ("walk fwd 0.5 m/s", walk_at(g1, 0.5)),
        ("turn in place 90", generated(g1, "a person turns left", 0)),
        ("small jump", generated(g1, "a person does a small jump", 0)),
    ]


CMU_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"
CMU_CLIPS = ("07_01", "09_01", "13_32", "16_27", "111_10", "111_37")


def cmu_capture(g1: G1Model, clip: str, method: str = "direction") -> RobotReference:
    """A real CMU capture (``../shared/data/cmu/<clip>.bvh``) through the file backend and a
    retargeter (``method``: "direction" or "position" matching).

    Raises:
        FileNotFoundError: the shared data is not there (tests skip on it).
    """
    from s3.generation.file import FileBackend
    if not (CMU_DIR / f"{clip}.bvh").is_file():
        raise FileNotFoundError(f"{CMU_DIR / (clip + '.bvh')} is absent (the shared CMU data)")
    motion = FileBackend(CMU_DIR).generate(f"{clip}.bvh", 0)
    if method == "direction":
        from s3.retarget.direction_matching import DirectionMatchingRetargeter
        return DirectionMatchingRetargeter(g1).retarget(motion)
    if method == "position":
        from s3.retarget.position_matching import PositionMatchingRetargeter
        return PositionMatchingRetargeter(g1).retarget(motion)
    raise ValueError(f"unknown retargeting method {method!r}: 'direction' or 'position'")


def procedural(g1: G1Model) -> list[tuple[str, RobotReference]]:
    """Procedural locomotion candidates (circle walk, jumps, side steps, a turn-around)."""
    captions = ("walks in a circle", "jumps forward", "steps sideways to the left",
                "walks forward and turns around", "jumps up and down")
    return [(c, generated(g1, f"a person {c}", 0)) for c in captions]
