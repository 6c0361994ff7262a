"""The procedural backend: vocabulary, phrasing, determinism, variety and motion quality."""

import numpy as np
import pytest

from s3 import humanml3d as hm

from motion_quality import bone_drift, max_frame_jump, max_joint_speed, max_stance_slide
from s3.generation import make_backend
from s3.generation.base import GenerationError
from s3.generation.procedural.text_plan import plan_text

SUITE = [
    "a person walks forward", "a person jogs in place", "a person runs forward",
    "a person paces back and forth", "a person takes a few steps", "a person sidesteps to the left",
    "a person walks up the stairs", "a person walks forward and stops", "a person turns left",
    "a person turns right", "a person turns around", "a person spins", "a person walks in a circle",
    "a person walks in a curve to the right", "a person walks backwards", "a person walks diagonally",
    "a person waves with the right hand", "a person raises both arms", "a person lifts his left hand",
    "a person reaches up", "a person claps", "a person punches", "a person throws a ball",
    "a person does a golf swing", "a person is drumming", "a person stretches his arms",
    "a person stretches the elbows", "a person puts a hand to his head", "a person touches the face",
    "a person covers his mouth", "a person holds a hand to the ear", "a person puts a hand on the chest",
    "a person puts hands on hips", "a person does arm circles", "a person flaps his arms",
    "a person shakes his hands", "a person pours water", "a person looks around", "a person squats",
    "a person bends down", "a person picks something up", "a person sits down and stands up",
    "a person kneels", "a person lunges", "a person crouches", "a person jumps in place",
    "a person jumps forward", "a person jumps sideways", "a person hops on one foot",
    "a person does jumping jacks", "a person bounces", "a person skips", "a person kicks",
    "a person dances", "a person balances on one leg", "a person stands still",
]


@pytest.fixture(scope="module")
def backend():
    return make_backend("procedural")


@pytest.mark.parametrize("prompt", SUITE)
def test_vocabulary_maps_to_a_primitive(prompt):
    actions = plan_text(prompt).actions()
    assert actions and all(a.matched_by == "keyword" for a in actions), prompt
    if "still" not in prompt:
        assert any(a.primitive != "idle" for a in actions), prompt


@pytest.mark.parametrize("prompt", SUITE)
def test_motion_quality(backend, prompt):
    for seed in (0, 1):
        clip = backend.generate(prompt, seed)
        j = clip.joints
        assert j.shape[1:] == (22, 3) and clip.fps == 20.0
        assert 2.0 <= clip.duration <= 10.0, clip.duration
        assert bone_drift(j) < 1e-3
        assert j[..., 2].min() > -0.01, "ground penetration"
        assert abs(j[0, list(hm.FOOT_JOINTS), 2].min()) < 1e-6, "not grounded"
        assert abs(hm.facing_yaw(j[0])) < 0.05 and np.abs(j[0, 0, :2]).max() < 1e-9
        assert max_stance_slide(j) < 0.02, "foot sliding"
        assert max_joint_speed(j) < 12.0, "faster than a human"
        assert max_frame_jump(j, clip.ballistic) < 0.05, "frame-to-frame jump"
        # It starts and ends at rest (arms down), so clips chain and blend into a stance.
        for frame in (j[0], j[-1]):
            assert frame[[hm.L_WRIST, hm.R_WRIST], 2].max() < frame[[hm.L_SHOULDER, hm.R_SHOULDER], 2].min() - 0.3


@pytest.mark.parametrize("prompt, expect", [
    ("A PERSON WAVES", ["wave"]),
    ("a person walks adn waves witn his right hand", ["walk", "wave"]),
    ("the man jumps, then squats", ["jump", "squat"]),
    ("figure seen walking before turning around", ["walk", "turn"]),
    ("a person sits down after waving", ["wave", "sit"]),
    ("someone claps while walking slowly", ["clap", "walk"]),
    ("a persn jumsp forwrd", ["jump"]),
])
def test_phrasing(prompt, expect):
    assert [a.primitive for a in plan_text(prompt).actions()] == expect


def test_modifiers_are_read():
    (a,) = plan_text("a person waves his left hand three times quickly").actions()
    assert (a.side, a.count) == (0, 3) and a.speed > 1.0
    (a,) = plan_text("the man turns around clockwise").actions()
    assert a.turn == "clockwise"
    (a,) = plan_text("a person walks counterclockwise in a circle lazily").actions()
    assert a.primitive == "circle" and a.turn == "counterclockwise" and a.speed < 1.0
    (a,) = plan_text("a person jogs on the spot").actions()
    assert a.direction == "in_place"
    (a,) = plan_text("a person sidesteps to the right several times").actions()
    assert a.direction == "right" and a.several
    (a,) = plan_text("a person claps twice").actions()
    assert a.count == 2


def test_sequence_is_executed_in_order(backend):
    clip = backend.generate("a person walks forward then jumps", 3)
    assert "walk" in clip.note and clip.note.index("walk") < clip.note.index("jump")
    x = clip.joints[:, 0, 0]
    assert x[-1] > 0.8  # walked forward


def test_turn_around_faces_back(backend):
    clip = backend.generate("a person turns around", 0)
    assert abs(abs(hm.facing_yaw(clip.joints[-1])) - np.pi) < np.radians(30)


def test_unknown_words_never_crash_and_say_what_they_became(backend):
    clip = backend.generate("a person greets", 0)
    assert "unknown 'greets' -> nearest primitive 'wave'" in clip.note
    clip = backend.generate("zzqx blorp", 0)
    assert "idle standing" in clip.note and clip.duration >= 2.0


def test_deterministic_and_varied(backend):
    a = backend.generate("a person squats", 5)
    b = backend.generate("a person squats", 5)
    assert np.array_equal(a.joints, b.joints)
    depths = [backend.generate("a person squats", s).joints[:, 0, 2].min() for s in range(6)]
    assert max(depths) - min(depths) > 0.08  # some samples squat deeper than others
    heights = [backend.generate("a person jumps in place", s).joints[:, 0, 2].max() for s in range(6)]
    assert max(heights) - min(heights) > 0.05


def test_duration_follows_the_prompt(backend):
    short = backend.generate("a person waves", 0).duration
    long = backend.generate("a person walks forward then turns around then walks back then squats", 0).duration
    assert short < long <= 10.0


def test_empty_prompt_is_refused(backend):
    with pytest.raises(GenerationError, match="empty"):
        backend.generate("   ", 0)
