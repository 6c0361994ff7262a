"""The wbc planner's closed forms agree with their recursive definitions (issue 13: the per-tick
plan is evaluated only where the controller reads it)."""

import numpy as np

from s3.policies import wbc_dcm


def _recursive_cop(phase, footholds, offset, upcoming, yaw, keep_forward, keep_lateral, com_xy):
    """The planned CoP frame by frame, as its docstring defines it: the mean of the stance
    feet's footholds, each moved by its offset kept keep**later along / across the heading."""
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    lat = np.array([-fwd[1], fwd[0]])
    out = np.zeros((phase.shape[0], 2))
    for k in range(phase.shape[0]):
        pos = []
        for s in (0, 1):
            if phase[k, s] >= 0:
                later = max(phase[k, s] - upcoming[s], 0)
                pos.append(footholds[s][phase[k, s]] + (offset[s] @ fwd) * keep_forward ** later * fwd
                           + (offset[s] @ lat) * keep_lateral ** later * lat)
        out[k] = np.mean(pos, axis=0) if pos else com_xy[k] + offset.mean(axis=0)
    return out


def test_planned_cop_matches_its_definition_per_offset():
    rng = np.random.default_rng(3)
    phase = np.stack([np.repeat(np.arange(4), 10), np.repeat(np.arange(4), 10) - 1], axis=1)
    phase[rng.random(phase.shape) < 0.3] = -1
    phase[5] = -1                                   # a flight frame
    footholds = [rng.random((4, 2)), rng.random((4, 2))]
    offsets = rng.normal(size=(2, 2, 2)) * 0.1
    upcoming = np.array([1, 0])
    com = rng.random((40, 2))
    centre, share = wbc_dcm.foothold_frames(phase, footholds)
    cop = wbc_dcm.planned_cop(centre, share, np.maximum(phase - upcoming, 0), offsets, 0.4, 0.7,
                              0.9, com)
    assert cop.shape == (2, 40, 2)
    for k in range(2):
        np.testing.assert_allclose(cop[k], _recursive_cop(phase, footholds, offsets[k], upcoming,
                                                          0.4, 0.7, 0.9, com), atol=1e-12)


def test_dcm_at_is_the_preview_at_that_frame():
    rng = np.random.default_rng(4)
    cop = rng.random((75, 2))
    xi = wbc_dcm.preview_dcm(cop, 3.3, 50.0)
    for j in (0, 1, 40, 73, 74):
        np.testing.assert_allclose(wbc_dcm.dcm_at(cop, 3.3, 50.0, j), xi[j], atol=1e-12)
    # Past the window: its last frame (the plan ends standing on its last CoP).
    np.testing.assert_allclose(wbc_dcm.dcm_at(cop, 3.3, 50.0, 200), cop[-1], atol=1e-12)
