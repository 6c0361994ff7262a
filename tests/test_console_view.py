"""The console's 3D view without a browser: the mesh geoms of the G1, their world poses per
frame from MuJoCo's kinematics, and the tracking curves under the view."""

import numpy as np
import pytest

pytest.importorskip("viser")

from s3.console_view import Trajectory, geom_poses, mesh_geoms, tracking_curves  # noqa: E402


def _standing(g1, frames=3, dx=0.0):
    base = np.tile([dx, 0.0, g1.nominal_pelvis_height], (frames, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    return Trajectory(np.zeros((frames, 29)), base, quat, 50.0)


def test_mesh_geoms_are_the_g1s_meshes(g1):
    geoms = mesh_geoms(g1.model)
    assert len(geoms) >= 20  # one or more per link
    for _, vertices, faces in geoms:
        assert vertices.shape[1] == 3 and faces.shape[1] == 3 and faces.max() < len(vertices)


def test_poses_follow_the_base_and_stand_on_the_floor(g1):
    ids = [g for g, _, _ in mesh_geoms(g1.model)]
    pos, quat = geom_poses(g1, _standing(g1), ids)
    assert pos.shape == (3, len(ids), 3) and quat.shape == (3, len(ids), 4)
    assert np.allclose(np.linalg.norm(quat, axis=2), 1.0)
    assert -0.05 < pos[0, :, 2].min() < 0.15  # the lowest mesh origin is near the floor
    moved, _ = geom_poses(g1, _standing(g1, dx=0.5), ids)
    assert np.allclose(moved[..., 0] - pos[..., 0], 0.5)


def test_tracking_curves_over_the_common_frames(g1):
    ref = _standing(g1, frames=5)
    sim = Trajectory(ref.joint_pos[:4] + 0.1, ref.base_pos[:4] + [0.03, 0.04, 0.0],
                     ref.base_quat[:4], 50.0)
    t, base, joints = tracking_curves(ref, sim)
    assert np.allclose(t, [0, 0.02, 0.04, 0.06])
    assert np.allclose(base, 0.05) and np.allclose(joints, 0.1)


def test_decimate_merges_close_vertices_and_drops_collapsed_faces():
    from s3.console_view import decimate
    # Two triangles of a 10 cm square, plus a sliver whose corners lie within 1 mm.
    v = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0],
                  [0.0002, 0.0002, 0], [0.0004, 0.0001, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 5], [2, 1, 0]])
    v2, f2 = decimate(v, f, cell_m=0.01)
    assert len(v2) == 4 and len(f2) == 2  # the sliver collapsed, the repeated face is one
    assert np.allclose(np.sort(np.linalg.norm(v2[f2].reshape(-1, 3), axis=1))[-1], np.hypot(0.1, 0.1))


def test_the_view_plays_the_reference_the_rollout_tracked(g1):
    # The rollout starts with the stance blend-in: the view's reference must too, or it plays
    # the clip seconds ahead of the robot and the curves show errors the verdict never saw.
    from helpers.reference_suite import wave
    from s3.console_view import executed_reference
    from s3.policies.wbc import WBCPolicy
    from s3.rollout import rollout_batch

    ref = wave(g1, both=False, seconds=2.0)
    res = rollout_batch(g1, WBCPolicy(g1), [ref])[0]
    shown = executed_reference(ref, g1)
    assert len(shown.joint_pos) == len(res.timeline.reference.joint_pos) > ref.num_frames
    sim = Trajectory(res.achieved_q, res.achieved_base_pos, res.achieved_base_quat, ref.fps)
    _, base, joints = tracking_curves(shown, sim)
    clip = res.timeline.clip_frames()[:len(joints)]
    # The curve's mean over the clip frames is the verdict's e (mean |q_sim - q_ref|).
    assert joints[clip].mean() == pytest.approx(res.verdict.tracking_error, rel=1e-6)
    assert base.max() < 0.1  # a wave in place: the base stays put
