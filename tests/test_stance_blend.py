"""The executed timeline's stance blends: soles on the floor from a crouched, tilted start, the
blends continuous with the clip, and the timeline held on its final stance for a lagging clock."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from s3 import g1_spec
from s3 import stance_blend
from s3.stance_blend import held_to, sole_clearance, with_stance_blends

sys.path.insert(0, str(Path(__file__).resolve().parent / "helpers"))
from crouched_start import crouched_and_tilted  # noqa: E402


def linear_height_clearance(g1, timeline, ref) -> np.ndarray:
    """Lowest sole point of the blend-in had the pelvis height been interpolated linearly
    between the stance and the clip's first frame (the earlier blend), m."""
    blend = timeline.reference
    n_in = int(np.count_nonzero(timeline.phase == 0))
    z0, z1 = g1.nominal_pelvis_height, ref.base_pos[0, 2]
    w = np.arange(n_in) / n_in
    w = 0.5 - 0.5 * np.cos(np.pi * w)
    pos = blend.base_pos[:n_in].copy()
    pos[:, 2] = z0 + (z1 - z0) * w
    return sole_clearance(g1, blend.joint_pos[:n_in], pos, blend.base_quat[:n_in])


def test_the_stance_stands_on_the_floor(g1):
    clearance = sole_clearance(g1, np.array(g1_spec.DEFAULT_STANCE)[None],
                               np.array([[0.0, 0.0, g1.nominal_pelvis_height]]),
                               np.array([[1.0, 0.0, 0.0, 0.0]]))
    assert abs(clearance[0]) < 1e-6


def test_blends_keep_the_soles_on_the_floor_from_a_crouched_tilted_start(g1):
    ref = crouched_and_tilted(g1)
    tl = with_stance_blends(ref, g1)
    r = tl.reference
    soles = sole_clearance(g1, r.joint_pos, r.base_pos, r.base_quat)
    blends = tl.phase != 1
    assert np.abs(soles[blends]).max() < 1e-6, "a blend frame floats or sinks"
    # The linear pelvis height the blends had before would sink the soles centimetres deep.
    assert linear_height_clearance(g1, tl, ref).min() < -0.02


def test_blends_start_at_the_stance_and_join_the_clip_without_jumps(g1):
    ref = crouched_and_tilted(g1)
    tl = with_stance_blends(ref, g1)
    r = tl.reference
    assert r.num_frames == ref.num_frames + 151 + 101
    np.testing.assert_allclose(r.joint_pos[0], g1_spec.DEFAULT_STANCE)
    np.testing.assert_allclose(r.base_pos[0], [0.3, -0.2, g1.nominal_pelvis_height])
    np.testing.assert_allclose(r.base_pos[-1], [0.3, -0.2, g1.nominal_pelvis_height])
    np.testing.assert_allclose(r.base_pos[tl.phase == 1], ref.base_pos)
    assert np.abs(np.diff(r.base_pos[:, 2])).max() < 0.01      # m per frame
    assert np.abs(np.diff(r.joint_pos, axis=0)).max() < 0.05   # rad per frame


def test_a_clip_that_starts_off_the_floor_is_blended_to_its_own_clearance(g1):
    ref = crouched_and_tilted(g1)
    ref.base_pos[:, 2] += 0.01  # the retargeter left the feet 1 cm up
    tl = with_stance_blends(ref, g1)
    r = tl.reference
    n_in = int(np.count_nonzero(tl.phase == 0))
    soles = sole_clearance(g1, r.joint_pos[:n_in], r.base_pos[:n_in], r.base_quat[:n_in])
    assert soles.min() > -1e-6 and soles.max() < 0.01 + 1e-6
    assert np.all(np.diff(soles) >= -1e-6)  # rises monotonically from the floor to 1 cm


def test_held_to_repeats_the_final_stance_at_rest_as_blend_out(g1):
    tl = with_stance_blends(crouched_and_tilted(g1), g1)
    n = tl.reference.num_frames
    assert held_to(tl, n - 5) is tl
    longer = held_to(tl, n + 30)
    r = longer.reference
    assert r.num_frames == n + 30 and longer.phase.shape == (n + 30,)
    assert (longer.phase[n:] == 2).all()
    np.testing.assert_array_equal(r.joint_pos[:n], tl.reference.joint_pos)
    np.testing.assert_array_equal(r.joint_pos[n:], np.tile(tl.reference.joint_pos[-1], (30, 1)))
    np.testing.assert_array_equal(r.base_pos[n:], np.tile(tl.reference.base_pos[-1], (30, 1)))
    assert not r.joint_vel[n:].any()


@pytest.mark.parametrize("blend_in, blend_out", [(0.0, 2.0), (3.0, 0.0)])
def test_one_sided_blends(g1, blend_in, blend_out):
    ref = crouched_and_tilted(g1)
    tl = with_stance_blends(ref, g1, blend_in, blend_out)
    expected = ref.num_frames + (151 if blend_in else 0) + (101 if blend_out else 0)
    assert tl.reference.num_frames == expected
    r = tl.reference
    soles = sole_clearance(g1, r.joint_pos, r.base_pos, r.base_quat)
    assert np.abs(soles).max() < 1e-6


def test_sole_clearance_of_the_capsule_feet_equals_mujocos_distance(g1, monkeypatch):
    # The closed form for capsules over the level floor is what mj_geomDistance computes.
    rng = np.random.default_rng(0)
    t = 40
    q = np.asarray(g1_spec.DEFAULT_STANCE) + rng.normal(scale=0.3, size=(t, 29))
    pos = np.column_stack([rng.normal(size=(t, 2)), rng.uniform(0.3, 1.0, size=t)])
    quat = rng.normal(size=(t, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    closed_form = sole_clearance(g1, q, pos, quat)
    monkeypatch.setattr(stance_blend, "_capsules_over_level_floor", lambda *args: False)
    np.testing.assert_array_equal(closed_form, sole_clearance(g1, q, pos, quat))
    assert closed_form.min() < 0.0 < closed_form.max()    # poses below and above the floor
