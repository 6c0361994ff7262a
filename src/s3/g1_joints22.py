"""G1 motion back to HumanML3D's 22 joints by forward kinematics.

The projection that puts a retargeted reference or an executed rollout into the format of the
human motion it came from: each HumanML3D joint is a fixed point on one robot body,
``body origin + R_body @ offset`` (offset in the body frame: x forward, y left, z up at the zero
pose), read after ``mj_kinematics``. It is the inverse of the retargeters' map: the position
retargeter pulls these same robot points onto the scaled human joints, and the direction
retargeter aims the bones between them along the human's.

Joints with a G1 body at the same place (pelvis, hips, knees, ankles, shoulders, elbows,
wrists) are that body's origin. The G1 has no spine, neck, collar or toe joints; those
HumanML3D joints are placed where a human's would be on the rigid body that carries them (the
torso link for the spine, neck, head and collars; the ankle roll link for the toes): this stands
in for interpolation between real joints, the torso being one rigid piece from the waist up.
Heights are of the default stance with the pelvis at ``nominal_pelvis_height``.

============  ======================  ================  ======================================
HumanML3D     robot body              offset (m)        why
============  ======================  ================  ======================================
pelvis        pelvis                  0                 the floating base, HumanML3D's root
l/r_hip       l/r_hip_roll_link       0                 hip roll axis, at hip height (0.63 m)
spine1        torso_link              (0, 0, 0.045)     31 %, 64 %, 77 % of the pelvis->
spine2        torso_link              (0, 0, 0.140)     shoulder height, as in SMPL; torso_link
spine3        torso_link              (0, 0, 0.180)     sits on the waist, 4.4 cm up the pelvis
l/r_knee      l/r_knee_link           0                 knee pitch axis
l/r_ankle     l/r_ankle_roll_link     0                 ankle joint centre, 3.5 cm over the sole
l/r_foot      l/r_ankle_roll_link     (0.10, 0, -0.03)  ball of the foot: 10 cm ahead of the
                                                        ankle (soles reach 14 cm), 5 mm over
                                                        the floor like SMPL's toe joint
neck          torso_link              (0, 0, 0.300)     bottom of the head shell (the head
head          torso_link              (0.01, 0, 0.400)  mesh spans torso z 0.28..0.49); centre
l/r_collar    torso_link              (0, +-0.06,       between the sternum and the shoulder
                                      0.255)            pitch joint (torso y +-0.10, z 0.248)
l/r_shoulder  l/r_shoulder_roll_link  0                 where shoulder pitch and roll axes meet
l/r_elbow     l/r_elbow_link          0                 elbow axis
l/r_wrist     l/r_wrist_yaw_link      0                 end of the wrist chain, 0.18 m from the
                                                        elbow (a scaled human forearm)
============  ======================  ================  ======================================

The result has the G1's proportions (about 0.78 of a HumanML3D subject's size); the evaluator's
feature conversion puts it on HumanML3D's skeleton (``joints_to_features(retarget=True)``, as
HumanML3D does for every clip).
"""

from __future__ import annotations

import mujoco
import numpy as np

from s3 import humanml3d as hm
from s3.g1_model import G1Model

KEYPOINT_BODIES: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    ("pelvis", "pelvis", (0.0, 0.0, 0.0)),
    ("left_hip", "left_hip_roll_link", (0.0, 0.0, 0.0)),
    ("right_hip", "right_hip_roll_link", (0.0, 0.0, 0.0)),
    ("spine1", "torso_link", (0.0, 0.0, 0.045)),
    ("left_knee", "left_knee_link", (0.0, 0.0, 0.0)),
    ("right_knee", "right_knee_link", (0.0, 0.0, 0.0)),
    ("spine2", "torso_link", (0.0, 0.0, 0.14)),
    ("left_ankle", "left_ankle_roll_link", (0.0, 0.0, 0.0)),
    ("right_ankle", "right_ankle_roll_link", (0.0, 0.0, 0.0)),
    ("spine3", "torso_link", (0.0, 0.0, 0.18)),
    ("left_foot", "left_ankle_roll_link", (0.10, 0.0, -0.03)),
    ("right_foot", "right_ankle_roll_link", (0.10, 0.0, -0.03)),
    ("neck", "torso_link", (0.0, 0.0, 0.30)),
    ("left_collar", "torso_link", (0.0, 0.06, 0.255)),
    ("right_collar", "torso_link", (0.0, -0.06, 0.255)),
    ("head", "torso_link", (0.01, 0.0, 0.40)),
    ("left_shoulder", "left_shoulder_roll_link", (0.0, 0.0, 0.0)),
    ("right_shoulder", "right_shoulder_roll_link", (0.0, 0.0, 0.0)),
    ("left_elbow", "left_elbow_link", (0.0, 0.0, 0.0)),
    ("right_elbow", "right_elbow_link", (0.0, 0.0, 0.0)),
    ("left_wrist", "left_wrist_yaw_link", (0.0, 0.0, 0.0)),
    ("right_wrist", "right_wrist_yaw_link", (0.0, 0.0, 0.0)),
)
"""(HumanML3D joint, robot body, offset in the body frame in m), in HumanML3D joint order."""

assert tuple(k[0] for k in KEYPOINT_BODIES) == hm.JOINT_NAMES


def keypoint_bodies(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """((22,) body ids, (22, 3) m offsets in each body's frame) of the HumanML3D keypoints."""
    ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
                    for _, body, _ in KEYPOINT_BODIES], dtype=np.int64)
    if (ids < 0).any():
        missing = [KEYPOINT_BODIES[i][1] for i in np.flatnonzero(ids < 0)]
        raise ValueError(f"robot model lacks the bodies {', '.join(missing)}")
    offsets = np.array([off for _, _, off in KEYPOINT_BODIES], dtype=np.float64)
    return ids, offsets


def keypoints_from_qpos(g1: G1Model, qpos: np.ndarray,
                        data: mujoco.MjData | None = None) -> np.ndarray:
    """(T, 22, 3) m world keypoints of (T, nq) MuJoCo configurations (one mj_kinematics each)."""
    q = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    model = g1.model
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise ValueError(f"qpos must be (T, {model.nq}) MuJoCo configurations (free joint "
                         f"position and wxyz quaternion, then the body joints), got {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError("qpos contains NaN or inf")
    ids, offsets = keypoint_bodies(model)
    data = data if data is not None else mujoco.MjData(model)
    xpos = np.empty((q.shape[0], len(ids), 3))
    xmat = np.empty((q.shape[0], len(ids), 9))
    for t in range(q.shape[0]):
        data.qpos[:] = q[t]
        mujoco.mj_kinematics(model, data)
        xpos[t] = data.xpos[ids]
        xmat[t] = data.xmat[ids]
    return xpos + np.einsum("tjab,jb->tja", xmat.reshape(q.shape[0], len(ids), 3, 3), offsets)


def resample_joints(joints: np.ndarray, fps_in: float, fps_out: float = hm.FPS) -> np.ndarray:
    """(T_out, 22, 3) joint positions of (T, 22, 3) samples at ``fps_in``, linear in time.

    ``T_out = floor(T * fps_out / fps_in + 0.5)`` frames at ``fps_out`` from t = 0 (the
    retargeters' rule: the same duration to half a frame; times past the last sample repeat it).
    """
    j = np.asarray(joints, dtype=np.float64)
    if fps_in <= 0 or fps_out <= 0:
        raise ValueError(f"frame rates must be positive, got {fps_in} -> {fps_out}")
    count = max(1, int(np.floor(j.shape[0] * fps_out / fps_in + 0.5)))
    at = np.clip(np.arange(count) * (fps_in / fps_out), 0.0, j.shape[0] - 1.0)
    lo = np.floor(at).astype(np.int64)
    hi = np.minimum(lo + 1, j.shape[0] - 1)
    u = (at - lo)[:, None, None]
    return j[lo] * (1.0 - u) + j[hi] * u


def qpos_to_joints22(g1: G1Model, qpos: np.ndarray, fps: float,
                     fps_out: float = hm.FPS) -> np.ndarray:
    """HumanML3D joints of a G1 trajectory.

    Args:
        g1: the model the trajectory belongs to.
        qpos: (T, nq) MuJoCo configurations at ``fps`` (nq = 36 for the 29-joint G1: base
            position m, base quaternion wxyz, 29 joint angles rad, MuJoCo order).
        fps: frame rate of ``qpos`` (50 for references and rollouts).
        fps_out: frame rate of the result (HumanML3D's 20).
    Returns:
        (T_out, 22, 3) m, world frame, Z-up, SMPL-22 order, G1 proportions.
    """
    return resample_joints(keypoints_from_qpos(g1, qpos), fps, fps_out)
