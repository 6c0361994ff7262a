"""The "file" backend: HumanML3D .npy, folders, BVH (synthetic and the CMU clips), bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from s3 import humanml3d as h
from s3.generation import make_backend
from s3.generation.base import GenerationError
from s3.generation.file import UNIT_SIZES, FileBackend

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
CMU = SHARED / "data" / "cmu"

# README of shared/data/cmu: frames (rest-pose frame included) and duration per clip.
CMU_CLIPS = {"07_01": (317, 2.64), "09_01": (149, 1.24), "111_10": (450, 3.75),
             "111_37": (325, 2.71), "13_32": (337, 2.81), "16_27": (244, 2.03)}

# HumanML3D's unit bone directions (t2m_raw_offsets), Y-up, left +X, forward +Z.
_DIRECTIONS = np.array([
    [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
    [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0],
    [1, 0, 0], [-1, 0, 0], [1, 0, 0], [-1, 0, 0], [1, 0, 0], [-1, 0, 0]], dtype=float)


def _humanml3d_clip(frames: int = 40, yaw_deg: float = 0.0) -> np.ndarray:
    """(T, 22, 3) m, Y-up: HumanML3D's skeleton in a T-pose walking 1 m/s along its facing.

    Faces +Z rotated by ``yaw_deg`` about +Y; pelvis starts at (0.3, 0.95, -0.2); the toes are
    the lowest joints (y = 0.02 at frame 0).
    """
    rest = np.zeros((22, 3))
    for j in range(1, 22):
        rest[j] = rest[h.PARENTS[j]] + h.BONE_LENGTHS[j] * _DIRECTIONS[j]
    rest[:, 1] -= rest[list(h.FOOT_JOINTS), 1].min() - 0.02
    yaw = np.radians(yaw_deg)
    rot = np.array([[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]])
    t = np.arange(frames) / 20.0
    forward = rot @ np.array([0.0, 0.0, 1.0])
    shift = np.array([0.3, 0.0, -0.2]) + t[:, None] * forward
    return (rest @ rot.T)[None] + shift[:, None, :]


# --- synthetic BVH: a Mixamo-named skeleton in centimetres, 30 fps, Y-up, facing +Z ----------

_BVH_SKELETON = [  # name, parent, offset (cm)
    ("Hips", None, (0, 0, 0)),
    ("LeftUpLeg", "Hips", (9, -5, 0)), ("LeftLeg", "LeftUpLeg", (0, -42, 0)),
    ("LeftFoot", "LeftLeg", (0, -40, 0)), ("LeftToeBase", "LeftFoot", (0, -7, 12)),
    ("RightUpLeg", "Hips", (-9, -5, 0)), ("RightLeg", "RightUpLeg", (0, -42, 0)),
    ("RightFoot", "RightLeg", (0, -40, 0)), ("RightToeBase", "RightFoot", (0, -7, 12)),
    ("Spine", "Hips", (0, 10, 0)), ("Spine1", "Spine", (0, 12, 0)),
    ("Spine2", "Spine1", (0, 12, 0)), ("Neck", "Spine2", (0, 15, 0)),
    ("Head", "Neck", (0, 10, 0)),
    ("LeftShoulder", "Spine2", (4, 10, 0)), ("LeftArm", "LeftShoulder", (12, 0, 0)),
    ("LeftForeArm", "LeftArm", (26, 0, 0)), ("LeftHand", "LeftForeArm", (25, 0, 0)),
    ("RightShoulder", "Spine2", (-4, 10, 0)), ("RightArm", "RightShoulder", (-12, 0, 0)),
    ("RightForeArm", "RightArm", (-26, 0, 0)), ("RightHand", "RightForeArm", (-25, 0, 0)),
]


def _write_bvh(path: Path, unit_m: float = 0.01, mirror: bool = False, drop: tuple = (),
               frames: int = 31, rest_frame: bool = False) -> Path:
    """A BVH of ``_BVH_SKELETON`` walking +Z at 1 m/s with swinging knees, 30 fps.

    ``unit_m``: metres per file unit; ``mirror``: negate X (the subject's left on -X);
    ``drop``: joint names to leave out (their children go too); ``rest_frame``: start with a
    CMU-style rest pose (whole-degree angles) before the motion.
    """
    scale = 0.01 / unit_m
    sx = -1.0 if mirror else 1.0
    kept = [j for j in _BVH_SKELETON if j[0] not in drop and j[1] not in drop]
    kept = [j for j in kept if j[1] is None or any(k[0] == j[1] for k in kept)]
    children = {n: [c for c in kept if c[1] == n] for n, _, _ in kept}
    lines = ["HIERARCHY"]

    def emit(joint: tuple, depth: int) -> None:
        name, parent, off = joint
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {sx * off[0] * scale:.6f} {off[1] * scale:.6f} "
                     f"{off[2] * scale:.6f}")
        if parent is None:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
                         "Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for child in children[name]:
            emit(child, depth + 1)
        if not children[name]:
            lines.extend([f"{pad}  End Site", pad + "  {",
                          f"{pad}    OFFSET 0 {5 * scale:.6f} 0", pad + "  }"])
        lines.append(pad + "}")

    emit(kept[0], 0)
    lines += ["MOTION", f"Frames: {frames + rest_frame}", "Frame Time: 0.0333333"]
    if rest_frame:
        lines.append(" ".join(["0", f"{94 * scale:.4f}", "0"] + ["0"] * (3 * len(kept))))
    for f in range(frames):
        t = f / 30.0
        row = [0.0, 94 * scale, 100 * t * scale, 0.0, 0.0, 0.0]
        for name, _, _ in kept[1:]:
            knee = 20.0 * np.sin(2 * np.pi * t) + 20.5 if name in ("LeftLeg", "RightLeg") else 0
            row += [0.0, knee, 0.0]  # knee flexion about X (positive: shank back)
        lines.append(" ".join(f"{v:.4f}" for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path


# --- HumanML3D .npy ------------------------------------------------------------------------


def test_make_backend_builds_the_file_backend(tmp_path):
    backend = make_backend("file", root=tmp_path)
    assert isinstance(backend, FileBackend) and backend.name == "file"


def test_npy_round_trip_converts_to_the_contract(tmp_path):
    yup = _humanml3d_clip()
    np.save(tmp_path / "walk.npy", yup.astype(np.float32))
    clip = FileBackend(tmp_path).generate("walk.npy", seed=7)
    j = clip.joints
    assert j.shape == yup.shape and clip.fps == 20 and clip.num_frames == 40
    assert clip.generator == "file" and clip.seed == 7 and "walk.npy" in clip.note
    # Facing +Z already, so only the Y-up -> Z-up axes and a translation separate the two.
    zup = h.yup_to_zup(yup)
    expected = zup - np.array([zup[0, 0, 0], zup[0, 0, 1], zup[0, list(h.FOOT_JOINTS), 2].min()])
    np.testing.assert_allclose(j, expected, atol=1e-5)
    assert abs(h.facing_yaw(j[0])) < 1e-6
    assert j[0, h.HEAD, 2] > j[0, h.PELVIS, 2] > 0.8  # Z is up
    assert j[0, h.L_HIP, 1] > 0 > j[0, h.R_HIP, 1]  # left is +Y
    assert j[-1, h.PELVIS, 0] > 1.9  # walked 1.95 m forward, along +X
    assert abs(j[0, list(h.FOOT_JOINTS), 2].min()) < 1e-9
    np.testing.assert_allclose(j[0, h.PELVIS, :2], 0, atol=1e-9)
    assert clip.ballistic.shape == (40,) and not clip.ballistic.any()


def test_npy_turned_clip_is_turned_to_face_x(tmp_path):
    np.save(tmp_path / "turned.npy", _humanml3d_clip(yaw_deg=-70))
    j = FileBackend(tmp_path).generate("turned.npy", 0).joints
    assert abs(h.facing_yaw(j[0])) < 1e-6
    assert j[-1, h.PELVIS, 0] > 1.9 and abs(j[-1, h.PELVIS, 1]) < 1e-6
    np.testing.assert_allclose(h.bone_lengths(j), h.bone_lengths(h.yup_to_zup(
        _humanml3d_clip(yaw_deg=-70))), atol=1e-9)


def test_absolute_path_inside_the_root_and_no_root_serves_nothing(tmp_path):
    np.save(tmp_path / "a.npy", _humanml3d_clip())
    assert FileBackend(tmp_path).generate(str(tmp_path / "a.npy"), 0).num_frames == 40
    assert FileBackend(tmp_path).generate("  a.npy  ", 0).num_frames == 40
    with pytest.raises(GenerationError, match="serves no files"):
        FileBackend().generate(str(tmp_path / "a.npy"), 0)


def test_folder_seed_cycles_through_sorted_files(tmp_path):
    for i, name in enumerate(["c.npy", "a.npy", "b.npy"]):
        np.save(tmp_path / name, _humanml3d_clip(frames=10 + i))
    (tmp_path / "readme.txt").write_text("not a clip")
    backend = FileBackend(tmp_path)
    lengths = {"a.npy": 11, "b.npy": 12, "c.npy": 10}
    for seed, name in [(0, "a.npy"), (1, "b.npy"), (2, "c.npy"), (3, "a.npy"), (-1, "c.npy")]:
        clip = backend.generate(".", seed)
        assert clip.num_frames == lengths[name] and name in clip.note, (seed, clip.note)
    batch = backend.generate_batch(".", [0, 1, 2])
    assert [c.num_frames for c in batch] == [11, 12, 10]


def test_deterministic_for_prompt_and_seed(tmp_path):
    _write_bvh(tmp_path / "m.bvh")
    a, b = FileBackend(tmp_path).generate("m.bvh", 3), FileBackend(tmp_path).generate("m.bvh", 3)
    np.testing.assert_array_equal(a.joints, b.joints)
    assert a.note == b.note


# --- bad input -------------------------------------------------------------------------------


def test_missing_file_names_the_prompt_and_the_roots(tmp_path):
    with pytest.raises(GenerationError) as e:
        FileBackend(tmp_path).generate("nope/walk.npy", 0)
    assert "'nope/walk.npy'" in str(e.value) and str(tmp_path.resolve()) in str(e.value)
    assert "names no .npy or .bvh file" in str(e.value)
    with pytest.raises(GenerationError, match="empty prompt"):
        FileBackend(tmp_path).generate("  ", 0)


def test_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(GenerationError, match="holds no .npy or .bvh files"):
        FileBackend(tmp_path).generate("empty", 0)


@pytest.mark.parametrize("shape", [(40, 21, 3), (40, 22), (40, 263), (1, 22, 3)])
def test_wrong_shape_says_found_and_expected(tmp_path, shape):
    np.save(tmp_path / "bad.npy", np.zeros(shape))
    with pytest.raises(GenerationError) as e:
        FileBackend(tmp_path).generate("bad.npy", 0)
    msg = str(e.value)
    assert "bad.npy" in msg
    if len(shape) != 3 or shape[1:] != (22, 3):
        assert str(shape) in msg and "(T, 22, 3)" in msg
    else:
        assert "at least 2 frames" in msg


def test_nan_and_inf_are_refused(tmp_path):
    for value in (np.nan, np.inf):
        clip = _humanml3d_clip()
        clip[5, 3, 1] = value
        np.save(tmp_path / "bad.npy", clip)
        with pytest.raises(GenerationError, match="NaN or inf"):
            FileBackend(tmp_path).generate("bad.npy", 0)


def test_non_metre_npy_and_garbage_npy(tmp_path):
    np.save(tmp_path / "cm.npy", _humanml3d_clip() * 100)
    with pytest.raises(GenerationError, match="metres"):
        FileBackend(tmp_path).generate("cm.npy", 0)
    (tmp_path / "junk.npy").write_bytes(b"not numpy at all")
    with pytest.raises(GenerationError, match="not a readable .npy"):
        FileBackend(tmp_path).generate("junk.npy", 0)


def test_unknown_extension_lists_the_supported(tmp_path):
    (tmp_path / "clip.fbx").write_text("x")
    with pytest.raises(GenerationError) as e:
        FileBackend(tmp_path).generate("clip.fbx", 0)
    assert ".fbx" in str(e.value) and ".npy" in str(e.value) and ".bvh" in str(e.value)


def test_corrupt_bvh(tmp_path):
    good = _write_bvh(tmp_path / "good.bvh").read_text().splitlines()
    cases = {
        "truncated.bvh": "\n".join(good[:-5]),  # fewer frames than "Frames:" says
        "garbage.bvh": "\n".join(good[:-1] + ["1 2 three"]),
        "text.bvh": "hello, not a BVH",
        "empty.bvh": "",
        "no_motion.bvh": "\n".join(good[: good.index("MOTION")]),
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(GenerationError, match="corrupt or unsupported BVH") as e:
            FileBackend(tmp_path).generate(name, 0)
        assert name in str(e.value)


def test_bvh_missing_joints_are_named(tmp_path):
    _write_bvh(tmp_path / "armless.bvh", drop=("LeftForeArm", "Head"))
    with pytest.raises(GenerationError) as e:
        FileBackend(tmp_path).generate("armless.bvh", 0)
    msg = str(e.value)
    assert "left_elbow" in msg and "left_wrist" in msg and "head" in msg
    assert "right_elbow" not in msg and "LeftForeArm" in msg  # the names it tried


def test_bvh_of_no_human_size_is_refused(tmp_path):
    _write_bvh(tmp_path / "tiny.bvh", unit_m=1e5)  # a leg of 8e-6 units
    with pytest.raises(GenerationError, match="cannot tell the BVH's units"):
        FileBackend(tmp_path).generate("tiny.bvh", 0)


# --- synthetic BVH ---------------------------------------------------------------------------


def test_alias_bvh_in_cm_maps_scales_and_resamples(tmp_path):
    _write_bvh(tmp_path / "walk.bvh")
    clip = FileBackend(tmp_path).generate("walk.bvh", 0)
    j = clip.joints
    assert clip.num_frames == 21 and clip.fps == 20  # 1 s at 30 fps -> 20 fps
    assert "scale 0.01 m/unit (cm" in clip.note and "alias-matched" in clip.note
    assert "rest-pose" not in clip.note and "mirrored" not in clip.note
    bl = h.bone_lengths(j)
    np.testing.assert_allclose(bl[0, [h.L_KNEE, h.L_ANKLE]], [0.42, 0.40], atol=1e-6)
    assert np.ptp(bl, axis=0).max() < 1e-3  # interpolation shortens bones by < 1 mm
    # Mixamo names map directly: spine1..3 = Spine, Spine1, Spine2.
    np.testing.assert_allclose(bl[0, [3, 6, 9, h.NECK, h.HEAD]], [0.10, 0.12, 0.12, 0.15, 0.10],
                               atol=1e-6)
    assert abs(h.facing_yaw(j[0])) < 1e-6 and j[0, h.L_HIP, 1] > 0
    assert abs(j[0, list(h.FOOT_JOINTS), 2].min()) < 1e-9
    assert j[0, h.L_FOOT, 0] > j[0, h.L_ANKLE, 0]  # toes point forward, +X
    assert 0.95 < j[-1, h.PELVIS, 0] < 1.05  # 1 m/s for 1 s along +X


def test_bvh_rest_frame_is_dropped_and_short_clips_refused(tmp_path):
    ref = FileBackend(tmp_path).generate(str(_write_bvh(tmp_path / "a.bvh")), 0)
    clip = FileBackend(tmp_path).generate(str(_write_bvh(tmp_path / "b.bvh", rest_frame=True)), 0)
    assert "dropped the rest-pose frame 0, 31 frames" in clip.note
    np.testing.assert_allclose(clip.joints, ref.joints, atol=1e-9)
    _write_bvh(tmp_path / "c.bvh", frames=1, rest_frame=True)
    with pytest.raises(GenerationError, match="1 motion frame"):
        FileBackend(tmp_path).generate("c.bvh", 0)


def test_bvh_units_are_detected(tmp_path):
    ref = FileBackend(tmp_path).generate(str(_write_bvh(tmp_path / "cm.bvh")), 0).joints
    for i, (unit, size) in enumerate(UNIT_SIZES.items()):
        clip = FileBackend(tmp_path).generate(str(_write_bvh(tmp_path / f"{i}.bvh", size)), 0)
        assert f"scale {size:.6g} m/unit ({unit}; leg 0.820 m)" in clip.note
        np.testing.assert_allclose(clip.joints, ref, atol=2e-4)  # 6-decimal offsets in file


def test_mirrored_bvh_is_reflected(tmp_path):
    ref = FileBackend(tmp_path).generate(str(_write_bvh(tmp_path / "ok.bvh")), 0)
    clip = FileBackend(tmp_path).generate(str(_write_bvh(tmp_path / "mirror.bvh", mirror=True)), 0)
    assert "mirrored" in clip.note and "mirrored" not in ref.note
    np.testing.assert_allclose(clip.joints, ref.joints, atol=1e-6)


# --- CMU motion capture ------------------------------------------------------------------------


def _toes_forward(j: np.ndarray) -> bool:
    """Whether the toes point the way the hips and shoulders face, in most frames."""
    yaw = np.array([h.facing_yaw(frame) for frame in j])
    forward = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    toes = (j[:, h.L_FOOT] - j[:, h.L_ANKLE] + j[:, h.R_FOOT] - j[:, h.R_ANKLE])[:, :2]
    return bool(np.median(np.sum(toes * forward, axis=1)) > 0.05)


@pytest.fixture(scope="module")
def cmu_clips() -> dict[str, h.MotionClip]:
    if not CMU.is_dir():
        pytest.skip(f"CMU test clips not found: {CMU} is absent (shared/ is not beside the repo)")
    backend = FileBackend(CMU)
    return {name: backend.generate(f"{name}.bvh", 0) for name in CMU_CLIPS}


@pytest.mark.parametrize("name", sorted(CMU_CLIPS))
def test_cmu_clip_loads_into_the_contract(cmu_clips, name):
    clip = cmu_clips[name]
    j = clip.joints
    frames, duration = CMU_CLIPS[name]
    assert clip.fps == 20 and j.shape[1:] == (22, 3)
    assert abs(clip.duration - duration) <= 1 / 20 + 1e-9, clip.duration
    assert f"{frames - 1} frames at 120 fps" in clip.note and "rest-pose" in clip.note
    assert "scale 0.0564444 m/unit" in clip.note and "floor drift" in clip.note
    bl = h.bone_lengths(j)
    assert np.ptp(bl, axis=0).max() < 1e-3  # rigid skeleton
    assert bl[0, 1:].min() > 0.05  # no zero-length bones (CMU's zero OFFSETs handled)
    legs = [bl[0, h.L_KNEE] + bl[0, h.L_ANKLE], bl[0, h.R_KNEE] + bl[0, h.R_ANKLE]]
    assert 0.75 < np.mean(legs) < 1.0
    assert abs(h.facing_yaw(j[0])) < 1e-6
    assert j[0, h.L_HIP, 1] > 0 > j[0, h.R_HIP, 1]
    assert _toes_forward(j) and "mirrored" not in clip.note
    assert abs(j[0, list(h.FOOT_JOINTS), 2].min()) < 1e-3
    np.testing.assert_allclose(j[0, h.PELVIS, :2], 0, atol=1e-9)
    assert (j[:, h.HEAD, 2] > j[:, h.PELVIS, 2]).all()
    if name == "111_10":  # "get up from chair": seated at frame 0, standing at the end
        assert 0.35 < j[0, h.PELVIS, 2] < 0.7 and j[-1, h.PELVIS, 2] > 0.8
    else:
        assert 0.8 < j[0, h.PELVIS, 2] < 1.1


def test_cmu_walk_moves_forward(cmu_clips):
    j = cmu_clips["07_01"].joints
    assert j[-1, h.PELVIS, 0] > 1.0 and abs(j[-1, h.PELVIS, 1]) < 0.5
    assert not cmu_clips["07_01"].ballistic.any()


def test_cmu_jump_leaves_the_ground(cmu_clips):
    clip = cmu_clips["13_32"]
    j = clip.joints
    rise = np.minimum(j[:, h.L_ANKLE, 2] - j[0, h.L_ANKLE, 2],
                      j[:, h.R_ANKLE, 2] - j[0, h.R_ANKLE, 2])
    assert rise.max() > 0.10
    assert clip.ballistic.any() and clip.ballistic[np.argmax(rise)]


def test_cmu_run_has_flight_phases(cmu_clips):
    assert cmu_clips["09_01"].ballistic.any()
