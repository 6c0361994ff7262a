"""The simulated G1: structure, physical parameters, settling on the band, bad model input."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from s3 import g1_spec
from s3.elastic_band import ElasticBand
from s3.errors import ModelError, SetupError
from s3.g1_model import G1ModelConfig, load_g1
from s3.pd_control import PDCommand, apply_pd


def _settle(g1, seconds, band_on=True):
    data = g1.make_data()
    band = ElasticBand(g1.pelvis_id, anchor=np.array([0, 0, g1.nominal_pelvis_height]),
                       enabled=band_on)
    cmd = PDCommand(q_target=g1_spec.DEFAULT_STANCE.copy())
    for _ in range(int(seconds / g1.dt)):
        apply_pd(g1, data, cmd)
        band.apply(g1.model, data)
        mujoco.mj_step(g1.model, data)
    return data


def test_29_hinges_in_unitree_motor_order(g1):
    m = g1.model
    assert m.nq == 36 and m.nv == 35 and m.nu == 29
    for i, name in enumerate(g1_spec.JOINT_NAMES):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        assert g1.qpos_adr[i] == 7 + i and g1.dof_adr[i] == 6 + i
        assert m.actuator_trnid[g1.actuator_ids[i], 0] == jid


def test_physical_parameters_follow_the_tables(g1):
    m = g1.model
    assert m.opt.timestep == pytest.approx(0.005)
    np.testing.assert_allclose(m.dof_armature[g1.dof_adr], g1_spec.ARMATURE)
    np.testing.assert_allclose(m.actuator_ctrlrange[g1.actuator_ids, 1], g1_spec.EFFORT_LIMIT)
    np.testing.assert_allclose(m.actuator_ctrlrange[g1.actuator_ids, 0], -g1_spec.EFFORT_LIMIT)
    np.testing.assert_allclose(m.jnt_range[1:, 0], g1_spec.JOINT_LOWER, atol=1e-4)
    np.testing.assert_allclose(m.jnt_range[1:, 1], g1_spec.JOINT_UPPER, atol=1e-4)
    # motors are plain torque actuators: the PD law is explicit, in S3's code
    assert np.all(m.actuator_gainprm[:, 0] == 1.0) and np.all(m.actuator_biastype == 0)
    assert np.all(m.dof_damping[g1.dof_adr] == 0.0)


def test_nominal_height_matches_sonic_init(g1):
    # SONIC initialises the default stance at 0.76 m; the kinematic value must be close.
    assert abs(g1.nominal_pelvis_height - g1_spec.SONIC_INIT_PELVIS_HEIGHT) < 0.02


def test_pd_on_band_settles_standing(g1):
    data = _settle(g1, 2.0)
    assert g1.feet_in_contact(data) == (True, True)
    assert abs(data.qpos[2] - g1.nominal_pelvis_height) < 0.02
    assert data.xmat[g1.pelvis_id][8] > 0.99  # pelvis upright
    assert np.abs(g1.joint_positions(data) - g1_spec.DEFAULT_STANCE).mean() < 0.05


def test_band_switches_off(g1):
    data = g1.make_data()
    band = ElasticBand(g1.pelvis_id, anchor=np.array([0, 0, 2.0]))
    assert np.linalg.norm(band.apply(g1.model, data)) > 0
    band.enabled = False
    band.apply(g1.model, data)
    assert not data.xfrc_applied.any()


def test_pd_torque_is_clipped_to_effort_limits(g1):
    data = g1.make_data()
    tau = apply_pd(g1, data, PDCommand(q_target=g1_spec.DEFAULT_STANCE + 3.0))
    np.testing.assert_allclose(np.abs(tau), g1_spec.EFFORT_LIMIT)


def test_sonic_mjcf_replaces_the_default(sonic_mjcf):
    g1 = load_g1(G1ModelConfig(mjcf=sonic_mjcf))
    assert g1.model.nu == 29 and g1.model.nq == 36  # hand joints removed, S3's motors only
    np.testing.assert_allclose(g1.model.dof_armature[g1.dof_adr], g1_spec.ARMATURE)
    data = _settle(g1, 1.5)
    assert g1.feet_in_contact(data) == (True, True)
    assert abs(data.qpos[2] - g1.nominal_pelvis_height) < 0.02


def test_missing_model_file_names_the_path(tmp_path):
    with pytest.raises(ModelError, match="not found: .*nope.xml"):
        load_g1(G1ModelConfig(mjcf=tmp_path / "nope.xml"))


def test_corrupt_model_file_is_refused(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='x'><geom size='oops'/>")
    with pytest.raises(ModelError, match="cannot parse robot model"):
        load_g1(G1ModelConfig(mjcf=bad))


def test_model_without_g1_joints_names_them(tmp_path):
    other = tmp_path / "other.xml"
    other.write_text("""<mujoco><worldbody><body name="pelvis"><freejoint/>
      <geom size="0.1"/><body name="b"><joint name="left_hip_pitch_joint"/><geom size="0.1"/>
      </body></body></worldbody></mujoco>""")
    with pytest.raises(ModelError, match="lacks 28 of the 29 G1 body joints.*left_hip_roll_joint"):
        load_g1(G1ModelConfig(mjcf=other))


def test_model_with_missing_mesh_is_refused(tmp_path, g1):
    copy = tmp_path / "g1.xml"
    copy.write_text(Path(g1.source).read_text())  # meshes are not beside the copy
    with pytest.raises(ModelError, match="mesh"):
        load_g1(G1ModelConfig(mjcf=copy))


def test_unfetched_default_model_says_how_to_fetch(tmp_path, monkeypatch):
    monkeypatch.setenv("S3_CACHE", str(tmp_path))
    with pytest.raises(SetupError, match=r"\./s3 setup"):
        load_g1()
