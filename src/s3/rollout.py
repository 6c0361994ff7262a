"""Deterministic MuJoCo rollouts of references under a tracking policy, several in lockstep.

Each robot starts at rest in the default stance on flat ground, at the reference's first
position and heading, and executes the reference *with its stance blends* (``s3.stance_blend``),
as the bridge will stream it. The policy runs at 50 Hz (one batched call per tick for all
robots); the explicit PD (``s3.pd_control``) applies its command at every 200 Hz physics step.
A robot that falls hard (pelvis below 0.25 m or tilt above 60 degrees) stops there; the verdict
is computed on what ran.

A policy may pause its reference clock (``Policy.reference_lag``: ``wbc`` holds a lift-off back
until the robot's weight is on the other foot). The rollout then does not stop at the timeline's
nominal end: it keeps simulating, giving the policy frames past the end (the final stance), until
the policy's clock has tracked the timeline's last frame, for at most
``s3.stance_blend.MAX_CLOCK_LAG_SECONDS`` beyond the end (``lag_bound_hit`` says when that cut
it short). Simulated frame k is judged against timeline frame k, the timeline held on its final
stance past its end (``s3.stance_blend.held_to``): the clock the operator sees, so a paused
controller is judged behind, and the bridge executes exactly these frames with the same policy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from s3 import criteria
from s3.g1_model import G1Model
from s3.pd_control import PDCommand, pd_torque, step_under_pd
from s3.robot_reference import RobotReference
from s3.stance_blend import (MAX_CLOCK_LAG_SECONDS, ExecutedTimeline, held_to,
                             with_stance_blends)

from s3.policies.base import Policy, RobotState


@dataclass
class RolloutResult:
    """One rollout: the verdict, what was simulated, and what it cost.

    achieved_q: (T', 29) rad, achieved_base_pos (T', 3) m, achieved_base_quat (T', 4) wxyz,
    one row per control frame (T' < T when the robot fell and the rollout stopped; T' > T when
    the policy's reference clock lagged and the rollout ran on). ``timeline``: the executed
    timeline as judged, held on its final stance to T' frames when T' > T.
    ``reference_lag``: s the policy's reference clock is behind the rollout's at the end (0 for
    policies without a private clock); ``lag_bound_hit``: the rollout stopped
    ``MAX_CLOCK_LAG_SECONDS`` after the timeline's end with the policy's clock still short of it.
    """

    verdict: criteria.Verdict
    policy: str
    timeline: ExecutedTimeline
    achieved_q: np.ndarray
    achieved_base_pos: np.ndarray
    achieved_base_quat: np.ndarray
    cpu_seconds: float
    reference_lag: float = 0.0
    lag_bound_hit: bool = False


def _state(datas: list[mujoco.MjData], q_at: slice | np.ndarray,
           v_at: slice | np.ndarray) -> RobotState:
    """The robots' states this tick: copies of their ``qpos`` / ``qvel`` rows, the joint parts
    at ``q_at`` / ``v_at`` (G1Model.qpos_adr / dof_adr, as ``_as_slice`` gives them)."""
    qpos = np.array([d.qpos for d in datas])
    qvel = np.array([d.qvel for d in datas])
    return RobotState(q=qpos[:, q_at], dq=qvel[:, v_at], base_pos=qpos[:, 0:3],
                      base_quat=qpos[:, 3:7], base_lin_vel=qvel[:, 0:3],
                      gyro=qvel[:, 3:6])  # free-joint angular velocity is in the body frame


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` (n,) int as a slice when it is a consecutive run (a view, not a copy, at each
    of the 200 Hz physics steps), else unchanged."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


def rollout_batch(g1: G1Model, policy: Policy, references: list[RobotReference],
                  stop_after_fall: bool = True) -> list[RolloutResult]:
    """Roll out ``references`` in lockstep under ``policy``; one result per reference."""
    t0 = time.process_time()
    timelines = [with_stance_blends(r, g1) for r in references]
    refs = [tl.reference for tl in timelines]
    if any(abs(r.fps * g1.dt * round(1.0 / (r.fps * g1.dt)) - 1.0) > 1e-9 for r in refs):
        raise ValueError("reference rate must divide the physics rate (50 Hz on 200 Hz)")
    substeps = int(round(1.0 / (refs[0].fps * g1.dt)))
    q_at, v_at, u_at = (_as_slice(np.asarray(a)) for a in (g1.qpos_adr, g1.dof_adr, g1.actuator_ids))
    datas = []
    for r in refs:
        d = mujoco.MjData(g1.model)
        yaw = 2.0 * np.arctan2(r.base_quat[0, 3], r.base_quat[0, 0])
        g1.reset_to_stance(d, pelvis_xy=(float(r.base_pos[0, 0]), float(r.base_pos[0, 1])), yaw=yaw)
        datas.append(d)
    # The joint state and actuator views of each robot, taken once (index runs as slices).
    views = ([(d.qpos[q_at], d.qvel[v_at], d.ctrl[u_at]) for d in datas]
             if all(isinstance(x, slice) for x in (q_at, v_at, u_at)) else None)
    policy.reset(refs)
    b = len(refs)
    # Per-robot bookkeeping as Python lists: the batch is small, and numpy's per-call cost at
    # every tick was a tenth of a rollout's CPU.
    frames = [r.num_frames for r in refs]
    bound = [n + int(round(MAX_CLOCK_LAG_SECONDS * r.fps)) for n, r in zip(frames, refs)]
    q_log = [np.zeros((n, 29)) for n in bound]
    qd_log = [np.zeros((n, 29)) for n in bound]
    pos_log = [np.zeros((n, 3)) for n in bound]
    quat_log = [np.zeros((n, 4)) for n in bound]
    length = list(bound)
    lag = [0] * b
    bound_hit = [False] * b
    active = [True] * b
    cos_fall_tilt = float(np.cos(criteria.FALL_TILT))
    for k in range(max(bound) + 1):
        for i in range(b):
            # Tick k would track frame k - lag: past the last one, the clock has finished.
            if active[i] and (k - lag[i] >= frames[i] or k >= bound[i]):
                active[i] = False
                length[i] = k
                bound_hit[i] = k - lag[i] < frames[i]
        if not any(active):
            break
        state = _state(datas, q_at, v_at)
        # Up-axis z component of each pelvis quaternion: cos(tilt) = 1 - 2 (x^2 + y^2).
        quat = state.base_quat
        cos_tilt = (1.0 - 2.0 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)).tolist()
        height = state.base_pos[:, 2].tolist()
        for i in range(b):
            if not active[i]:
                continue
            q_log[i][k], qd_log[i][k] = state.q[i], state.dq[i]
            pos_log[i][k], quat_log[i][k] = state.base_pos[i], state.base_quat[i]
            if stop_after_fall and (height[i] < criteria.FALL_PELVIS_HEIGHT or
                                    cos_tilt[i] < cos_fall_tilt):
                active[i] = False
                length[i] = k + 1
        if not any(active):
            break
        command = policy.act(state, np.full(b, k, dtype=np.int64))
        lag = np.asarray(policy.reference_lag(b), dtype=np.int64).tolist()
        for i in range(b):
            if not active[i]:
                continue
            d = datas[i]
            cmd = PDCommand(q_target=command.q_target[i], dq_target=command.dq_target[i],
                            tau_ff=command.tau_ff[i], kp=command.kp[i], kd=command.kd[i])
            if views is not None:
                step_under_pd(g1.model, d, cmd, substeps, *views[i])
            else:
                for _ in range(substeps):
                    d.ctrl[u_at] = pd_torque(cmd, d.qpos[q_at], d.qvel[v_at])
                    mujoco.mj_step(g1.model, d)
            if not math.isfinite(d.qpos.sum()):   # a NaN or inf anywhere makes the sum one
                active[i] = False
                length[i] = k + 1
    cpu = (time.process_time() - t0) / max(b, 1)
    results = []
    for i, tl in enumerate(timelines):
        n = int(length[i])
        judged = held_to(tl, n)
        r = judged.reference
        verdict = criteria.evaluate(
            sim_height=pos_log[i][:n, 2], sim_quat=quat_log[i][:n], sim_q=q_log[i][:n],
            ref_height=r.base_pos[:, 2], ref_quat=r.base_quat, ref_q=r.joint_pos,
            ref_qdot=r.joint_vel, phase=judged.phase, fps=r.fps, sim_qdot=qd_log[i][:n],
            sim_xy=pos_log[i][:n, :2], ref_xy=r.base_pos[:, :2])
        results.append(RolloutResult(verdict=verdict, policy=policy.name, timeline=judged,
                                     achieved_q=q_log[i][:n], achieved_base_pos=pos_log[i][:n],
                                     achieved_base_quat=quat_log[i][:n], cpu_seconds=cpu,
                                     reference_lag=float(lag[i]) / r.fps,
                                     lag_bound_hit=bool(bound_hit[i])))
    return results
