"""Degenerate source skeletons are refused by one validation, before either retargeter's solver."""

import numpy as np
import pytest

from s3 import humanml3d as hm
from s3.g1_model import load_g1
from s3.humanml3d import MotionClip

from s3.generation import make_backend
from s3.retarget.base import RetargetError
from s3.retarget.direction_matching import DirectionMatchingRetargeter
from s3.retarget.position_matching import PositionMatchingRetargeter
from s3.retarget.source_check import DegenerateSkeleton, checked_source

SPINE1 = hm.JOINT_NAMES.index("spine1")


@pytest.fixture(scope="module")
def good():
    return make_backend("procedural").generate("a person waves", 0).joints


@pytest.fixture(scope="module")
def retargeters():
    g1 = load_g1()
    return [DirectionMatchingRetargeter(g1), PositionMatchingRetargeter(g1)]


def spine1_on_pelvis(j):
    j[:, SPINE1] = j[:, hm.PELVIS]  # the input: the pelvis frame has no up axis
    return j


def wrist_on_elbow(j):
    j[:, hm.L_WRIST] = j[:, hm.L_ELBOW]
    return j


def hips_together(j):
    j[:, hm.L_HIP] = j[:, hm.R_HIP] = 0.5 * (j[:, hm.L_HIP] + j[:, hm.R_HIP])
    return j


def shin_collapses(j):
    j[10:15, hm.R_ANKLE] = j[10:15, hm.R_KNEE] + 0.05 * (j[10:15, hm.R_ANKLE] - j[10:15, hm.R_KNEE])
    return j


def shoulders_along_spine(j):
    mid = 0.5 * (j[:, hm.L_SHOULDER] + j[:, hm.R_SHOULDER])
    j[:, hm.L_SHOULDER] = mid + np.array([0.0, 0.0, 0.1])
    j[:, hm.R_SHOULDER] = mid - np.array([0.0, 0.0, 0.1])
    return j


def inf_joint(j):
    j[7, hm.HEAD, 2] = np.inf
    return j


DEGENERATE = [
    (spine1_on_pelvis, r"bone pelvis -> spine1 is 0\.0 mm long at frame 0"),
    (wrist_on_elbow, r"bone left_elbow -> left_wrist is 0\.0 mm"),
    (hips_together, r"right_hip and left_hip are 0\.0 mm apart .* pelvis frame has no left axis"),
    (shin_collapses, r"bone right_knee -> right_ankle collapses to .* at frame 10"),
    (shoulders_along_spine, r"chest frame is degenerate at frame 0"),
    (inf_joint, r"NaN or inf \(first: head at frame 7\)"),
]


@pytest.mark.parametrize("mutate, message", DEGENERATE, ids=[m.__name__ for m, _ in DEGENERATE])
def test_both_retargeters_refuse_a_degenerate_skeleton_before_solving(retargeters, good, mutate,
                                                                      message, monkeypatch):
    joints = mutate(good.copy())
    for retargeter in retargeters:
        def no_solver(*args, **kwargs):
            raise AssertionError(f"{retargeter.name} ran its solver on a degenerate skeleton")
        monkeypatch.setattr(retargeter, "solve", no_solver)
        with pytest.raises(DegenerateSkeleton, match=message):
            retargeter.retarget(MotionClip(joints=joints))


def test_degenerate_skeleton_is_a_retarget_error(good):
    assert issubclass(DegenerateSkeleton, RetargetError)
    with pytest.raises(RetargetError, match="degenerate skeleton"):
        checked_source(MotionClip(joints=spine1_on_pelvis(good.copy())))


def test_real_and_generated_skeletons_pass(good):
    from pathlib import Path
    clips = [make_backend("procedural").generate(p, s).joints for s in (0, 1) for p in (
        "a person squats", "a person jumps forward", "a person bends down", "a person kneels down",
        "a person does jumping jacks", "a person sits down")]
    cmu = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"
    if cmu.is_dir():
        files = make_backend("file", root=cmu)
        clips += [files.generate(str(f), 0).joints for f in sorted(cmu.glob("*.bvh"))]
    for joints in clips:
        np.testing.assert_array_equal(checked_source(MotionClip(joints=joints)), joints)
