"""``holosoma_wbt``: Amazon FAR's trained G1 whole-body tracker, and the dance it embeds.

The ONNX file (``wbt/*_g1_29dof_dancing.onnx``) holds two things: an MLP from the 154-d
observation (``s3.policies.holosoma_obs.TRACKER_LAYOUT``) to 29 actions, and a table of the
reference motion it was trained on, indexed by the ``time_step`` input (float32 (1, 1),
truncated to an integer frame at 50 Hz, clamped above to the last frame; negative values wrap,
so they are never fed). The actions do not depend on ``time_step`` (the same observation gives
the same actions at every time step): the tracker follows whatever reference its observation
describes. So this policy, like ``wbc``, tracks the timeline the rollout or the bridge gives it
(blends included): during the 3 s stance blend-in it is asked for the blend from S3's stance to
the clip's first frame, as holosoma's deployment holds time step 0 before the clip is started;
its clock is the timeline's (no private clock, no pause).

``embedded_reference`` runs the network over every time step and returns the table as an
``s3.robot_reference.RobotReference``. The file's root pose (``ref_pos_xyz``,
``ref_quat_xyzw``) is the torso link's (holosoma's reference body, ``torso_link``), so the
pelvis pose is recovered through the waist joints.

Observation: ``motion_ref_ori_b`` is the reference torso orientation in the robot's torso frame
(both from the pelvis orientation and the waist joints); holosoma removes the initial yaw of
each, which the rollout and the bridge make equal by starting the robot on the reference's
heading. ``uses_base_state`` is False: it reads the IMU orientation and gyro and the joints.
"""

from __future__ import annotations

import mujoco
import numpy as np
from onnx import load as onnx_load
from scipy.spatial.transform import Rotation

from s3 import g1_spec
from s3.g1_model import G1Model
from s3.robot_reference import ROBOT_FPS, RobotReference

from s3.policies.base import Policy, PolicyCommand, PolicyError, RobotState
from s3.policies.holosoma_obs import TRACKER_LAYOUT, relative_orientation_6d
from s3.policies.holosoma_onnx import (ACTION_CLIP, DEFAULT_ANGLES, OBS_CLIP, TRACKER_FILES,
                                       HolosomaFile, load_holosoma_file, tracker_action_scale)

_INPUTS = ("obs", "time_step")


class TorsoKinematics:
    """The torso link's pose relative to the pelvis as a function of the joints (MuJoCo FK of
    S3's G1 model, on a private MjData)."""

    def __init__(self, g1: G1Model):
        self.g1 = g1
        self.data = mujoco.MjData(g1.model)

    def torso_in_pelvis(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) m and (N, 4) w, x, y, z: torso pose in the pelvis frame for (N, 29) rad."""
        d, g1 = self.data, self.g1
        pos, quat = np.zeros((q.shape[0], 3)), np.zeros((q.shape[0], 4))
        d.qpos[:] = 0.0
        d.qpos[3] = 1.0
        for i, qi in enumerate(q):
            d.qpos[g1.qpos_adr] = qi
            mujoco.mj_kinematics(g1.model, d)
            pos[i], quat[i] = d.xpos[g1.torso_id] - d.xpos[g1.pelvis_id], d.xquat[g1.torso_id]
        return pos, quat

    def torso_quat(self, base_quat: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(N, 4) w, x, y, z world torso orientation of (N, 4) pelvis orientations and joints."""
        _, rel = self.torso_in_pelvis(q)
        return (Rotation.from_quat(base_quat, scalar_first=True)
                * Rotation.from_quat(rel, scalar_first=True)).as_quat(scalar_first=True)

    def pelvis_pose(self, torso_pos: np.ndarray, torso_quat: np.ndarray, q: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) m, (N, 4) wxyz world pelvis pose of a world torso pose and the joints."""
        rel_pos, rel_quat = self.torso_in_pelvis(q)
        pelvis = (Rotation.from_quat(torso_quat, scalar_first=True)
                  * Rotation.from_quat(rel_quat, scalar_first=True).inv())
        return torso_pos - pelvis.apply(rel_pos), pelvis.as_quat(scalar_first=True)


def embedded_clip_length(hfile: HolosomaFile) -> int:
    """Frames of the motion table a tracker file embeds (the rows its ``time_step`` indexes)."""
    graph = onnx_load(str(hfile.path), load_external_data=False).graph
    tables = {n.output[0]: n.attribute[0].t.dims for n in graph.node if n.op_type == "Constant"}
    tables.update({i.name: i.dims for i in graph.initializer})
    for node in graph.node:
        if node.op_type == "Gather" and node.output[0] == "joint_pos":
            return int(tables[node.input[0]][0])
    raise PolicyError(f"{hfile.path.name}: no embedded joint_pos table found")


def embedded_reference(hfile: HolosomaFile, g1: G1Model) -> RobotReference:
    """The dance a tracker file embeds, as a 50 Hz reference in MuJoCo order (the network run
    at every time step; velocities are the file's, not differences)."""
    n = embedded_clip_length(hfile)
    obs = np.zeros((1, TRACKER_LAYOUT.size), dtype=np.float32)
    outputs = ["joint_pos", "joint_vel", "ref_pos_xyz", "ref_quat_xyzw"]
    rows = [hfile.session.run(outputs, {"obs": obs, "time_step": np.array([[t]], np.float32)})
            for t in range(n)]
    jp, jv, pos, quat_xyzw = (np.concatenate([r[k] for r in rows]).astype(float)
                              for k in range(4))
    q = jp[:, hfile.to_mujoco]
    torso_quat = Rotation.from_quat(quat_xyzw).as_quat(scalar_first=True)
    base_pos, base_quat = TorsoKinematics(g1).pelvis_pose(pos, torso_quat, q)
    return RobotReference(joint_pos=q, joint_vel=jv[:, hfile.to_mujoco], base_pos=base_pos,
                          base_quat=base_quat, fps=ROBOT_FPS, retargeter="holosoma-embedded",
                          note=f"reference embedded in {hfile.path.name}")


class HolosomaTrackerPolicy(Policy):
    """The trained tracker on S3's timeline: PD targets default + scale * action at 50 Hz, the
    file's kp/kd, no feed-forward."""

    uses_base_state = False

    def __init__(self, variant: str = "ppo", g1: G1Model | None = None, threads: int = 1):
        if variant not in TRACKER_FILES:
            raise PolicyError(f"unknown holosoma tracker {variant!r}; known: {sorted(TRACKER_FILES)}")
        self.name = "holosoma_wbt" if variant == "ppo" else f"holosoma_wbt_{variant}"
        self.file = load_holosoma_file(TRACKER_FILES[variant], _INPUTS, threads)
        if g1 is None:
            from s3.g1_model import load_g1
            g1 = load_g1()
        self.kinematics = TorsoKinematics(g1)
        self.g1 = g1
        self.action_scale = tracker_action_scale(self.file.kp)
        self.references: list[RobotReference] = []
        self.last_action = np.zeros((0, 29))
        self.ref_torso: list[np.ndarray] = []

    def embedded_reference(self) -> RobotReference:
        """The dance this file was trained on (see :func:`embedded_reference`)."""
        return embedded_reference(self.file, self.g1)

    def reset(self, references: list[RobotReference]) -> None:
        self.references = references
        self.last_action = np.zeros((len(references), 29))  # file order
        self.ref_torso = [self.kinematics.torso_quat(r.base_quat, r.joint_pos) for r in references]

    def observation(self, state: RobotState, frame: np.ndarray) -> np.ndarray:
        """(B, 154) float32 observation of this tick (see the module doc)."""
        f = self.file.to_file
        idx = [min(int(k), r.num_frames - 1) for r, k in zip(self.references, frame)]
        ref_q = np.stack([r.joint_pos[k] for r, k in zip(self.references, idx)])
        ref_dq = np.stack([r.joint_vel[k] for r, k in zip(self.references, idx)])
        ref_torso = np.stack([t[k] for t, k in zip(self.ref_torso, idx)])
        robot_torso = self.kinematics.torso_quat(state.base_quat, state.q)
        return TRACKER_LAYOUT.assemble({
            "motion_command": np.concatenate([ref_q[:, f], ref_dq[:, f]], axis=1),
            "motion_ref_ori_b": relative_orientation_6d(robot_torso, ref_torso),
            "base_ang_vel": state.gyro,
            "dof_pos": (state.q - DEFAULT_ANGLES)[:, f],
            "dof_vel": state.dq[:, f],
            "actions": self.last_action,
        }, OBS_CLIP)

    def act(self, state: RobotState, frame: np.ndarray) -> PolicyCommand:
        obs = self.observation(state, frame)
        b = obs.shape[0]
        zero_step = np.zeros((1, 1), np.float32)  # actions do not depend on it (module doc)
        actions = np.concatenate([self.file.session.run(["actions"], {
            "obs": obs[i:i + 1], "time_step": zero_step})[0] for i in range(b)])
        self.last_action = np.clip(actions.astype(float), -ACTION_CLIP, ACTION_CLIP)
        q_target = DEFAULT_ANGLES + self.action_scale * self.last_action[:, self.file.to_mujoco]
        return PolicyCommand(q_target=q_target, dq_target=np.zeros((b, 29)),
                             kp=np.tile(self.file.kp, (b, 1)), kd=np.tile(self.file.kd, (b, 1)),
                             tau_ff=np.zeros((b, g1_spec.NUM_JOINTS)))
