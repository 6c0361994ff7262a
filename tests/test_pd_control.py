"""The held PD command: the fused physics-step loop equals the reference law step by step."""

import mujoco
import numpy as np
import pytest

from s3 import g1_spec
from s3.pd_control import PDCommand, pd_torque, step_under_pd


def _command(g1):
    rng = np.random.default_rng(3)
    # Large offsets so that some joints saturate at their effort limits.
    return PDCommand(q_target=g1_spec.DEFAULT_STANCE + rng.normal(0.0, 0.8, 29),
                     dq_target=rng.normal(0.0, 1.0, 29), tau_ff=rng.normal(0.0, 20.0, 29),
                     kp=g1_spec.KP * 0.7, kd=g1_spec.KD * 1.3)


def test_step_under_pd_is_bit_identical_to_the_per_step_law(g1):
    cmd = _command(g1)
    ref, fused = g1.make_data(), g1.make_data()
    q, dq, ctrl = (fused.qpos[g1.qpos_adr[0]:g1.qpos_adr[-1] + 1],
                   fused.qvel[g1.dof_adr[0]:g1.dof_adr[-1] + 1],
                   fused.ctrl[g1.actuator_ids[0]:g1.actuator_ids[-1] + 1])
    saturated = False
    for _ in range(25):
        for _ in range(4):
            tau = pd_torque(cmd, ref.qpos[g1.qpos_adr], ref.qvel[g1.dof_adr])
            saturated |= bool(np.any(np.abs(tau) == g1_spec.EFFORT_LIMIT))
            ref.ctrl[g1.actuator_ids] = tau
            mujoco.mj_step(g1.model, ref)
        step_under_pd(g1.model, fused, cmd, 4, q, dq, ctrl)
    assert saturated
    assert np.array_equal(ref.qpos, fused.qpos) and np.array_equal(ref.qvel, fused.qvel)
    assert np.array_equal(ref.ctrl, fused.ctrl)


def test_step_under_pd_refuses_copies_of_the_state(g1):
    data = g1.make_data()
    with pytest.raises(ValueError, match="views"):
        step_under_pd(g1.model, data, _command(g1), 1, data.qpos[g1.qpos_adr],
                      data.qvel[g1.dof_adr], data.ctrl[g1.actuator_ids])
