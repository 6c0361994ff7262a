"""The "file" backend: plays back recorded motion (HumanML3D .npy joints or BVH motion capture).

The prompt names a file, or a folder, absolute or relative to the backend's ``root``. Only
files inside the configured ``roots`` are served (the generator's parameters ``file_roots``,
default its ``file_root``; none when unset): the path is resolved (symbolic links, ``..``,
``~``) and checked against the roots, then must be a regular file, all before anything is
opened; it is opened without following a last link and without blocking (a FIFO named x.npy
is refused, not waited on). Every such refusal has one reason, the same whether the file
exists or not, so that prompts cannot probe the file system. A .npy's header is read first
and an array larger than a candidate may be (``MAX_NPY_ELEMENTS``) is refused before it is
loaded; files over ``MAX_FILE_BYTES`` are not read.

* ``*.npy``: HumanML3D joint positions (``new_joints``), (T, 22, 3) float, metres, Y-up, the
  subject's left on +X, facing +Z, 20 fps (research/momask.md 2.2).
* ``*.bvh``: motion capture. Parsed with pybvh, forward kinematics gives every joint's global
  position, the skeleton is mapped onto the 22 HumanML3D joints (``_map_skeleton``), scaled to
  metres (``_detect_unit``) and resampled to 20 fps.
* a folder: its .npy and .bvh files in sorted name order; the seed picks one
  (``seed % count``), so the N candidates of a request cycle through the folder.

Every clip then goes Y-up -> Z-up (``yup_to_zup``) and through ``normalize``: the contract of
``s3.humanml3d`` (facing +X, frame-0 pelvis at x = y = 0, the lowest foot joint of frame 0 on
z = 0, 20 fps).

Why pybvh (0.9.0 of 2026-09, MIT) for BVH: of the PyPI parsers, ``bvh`` 0.3 is unmaintained
since 2017 and does no forward kinematics; ``bvhio`` 1.5.4 (2025-10, needs PyGLM and
spatial-transform) computes in float32 through per-frame, per-joint Python objects, and its
reader loops forever on a truncated file (its line reader never sees end of file), which a
server cannot afford. pybvh is maintained, reads the motion
into numpy arrays and does vectorised float64 forward kinematics (it matches an independent
FK to 1e-14 on the CMU clips), and rejects truncated or malformed files with a ValueError
that names the problem. Its one required dependency is matplotlib (for its plotting
subpackage, which the reader never imports); that is the price, paid in the lock file.
pybvh refuses position channels on non-root joints; such files get a GenerationError.

Units: BVH has none. The leg length (hip -> knee -> ankle bone lengths) in file units picks,
among the usual unit sizes (m, cm, mm, inch, CMU's 1/0.45 inch), the one that makes it closest
to a human's ~0.85 m; a file that no unit makes human-sized is refused.
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybvh

from s3 import bounds
from s3.humanml3d import (FOOT_JOINTS, FPS, HEAD, JOINT_NAMES, L_ANKLE, L_FOOT, L_HIP, NUM_JOINTS,
                          PELVIS, R_ANKLE, R_FOOT, R_HIP, MotionClip, normalize, validate,
                          both_feet_off_ground, yup_to_zup)
from s3.generation.base import GenerationError, GeneratorBackend

SUPPORTED_SUFFIXES = (".npy", ".bvh")

MAX_FILE_BYTES = 64 * 2**20
"""bytes, largest file read: a 60 s, 120 fps CMU BVH is about 5 MB."""
MAX_NPY_ELEMENTS = bounds.CANDIDATE_MAX_FRAMES * NUM_JOINTS * 3
"""Largest .npy array loaded: the longest candidate (60 s at 20 fps) of 22 joints x 3."""

UNIT_SIZES: dict[str, float] = {
    "m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "CMU unit (1/0.45 inch)": 0.0254 / 0.45}
"""Unit name -> metres per unit: the candidates ``_detect_unit`` chooses among."""

TYPICAL_LEG_M = 0.85
"""m, hip-to-ankle length (thigh + shank) of an adult: the target of unit detection."""
HUMAN_LEG_RANGE_M = (0.55, 1.25)
"""m, leg lengths accepted after scaling (children to tall adults)."""

FLOOR_WINDOW_S = 0.5
"""s, window at the start and at the end of a clip in which the floor height is measured."""

# HumanML3D limb joints -> BVH joint names tried in order, compared without case and without a
# "namespace:" prefix (mixamorig:LeftArm). {S}: Left/Right (CMU, Mixamo), {s}: L/R (SMPL
# names), {x}: l/r (Poser/DAZ). The first entry is the CMU name.
_LIMB_ALIASES: dict[str, tuple[str, ...]] = {
    "hip": ("{S}UpLeg", "{S}Hip", "{S}Thigh", "{S}UpperLeg", "{s}_Hip", "{x}Thigh"),
    "knee": ("{S}Leg", "{S}Knee", "{S}Shin", "{S}LowerLeg", "{s}_Knee", "{x}Shin"),
    "ankle": ("{S}Foot", "{S}Ankle", "{s}_Ankle", "{x}Foot"),
    "foot": ("{S}ToeBase", "{S}Toe", "{S}Toes", "{s}_Foot", "{x}Toe"),
    "collar": ("{S}Shoulder", "{S}Collar", "{S}Clavicle", "{s}_Collar", "{x}Collar"),
    "shoulder": ("{S}Arm", "{S}UpperArm", "{S}UpArm", "{s}_Shoulder", "{x}Shldr"),
    "elbow": ("{S}ForeArm", "{S}Elbow", "{S}LowerArm", "{s}_Elbow", "{x}ForeArm"),
    "wrist": ("{S}Hand", "{S}Wrist", "{s}_Wrist", "{x}Hand"),
}
_CENTRE_ALIASES: dict[str, tuple[str, ...]] = {
    "pelvis": ("Hips", "Pelvis", "Hip", "Root"),
    "head": ("Head",),
}


def _limb_aliases(limb: str, left: bool) -> tuple[str, ...]:
    S, s, x = ("Left", "L", "l") if left else ("Right", "R", "r")
    return tuple(a.format(S=S, s=s, x=x) for a in _LIMB_ALIASES[limb])


def _key(name: str) -> str:
    """A joint name as the alias table compares it: no namespace prefix, lower case."""
    return name.rsplit(":", 1)[-1].lower()


class FileBackend(GeneratorBackend):
    """Serves the motion stored in the file (or folder) that the prompt names.

    Args:
        root: folder that relative prompts are resolved against (default: the current one).
    """

    name = "file"

    def __init__(self, root: str | Path | None = None,
                 roots: Sequence[str | Path] | None = None) -> None:
        given = [Path(r).expanduser() for r in roots] if roots is not None else (
            [Path(root).expanduser()] if root is not None else [])
        self.roots = [Path(os.path.realpath(r)) for r in given if str(r)]
        self.root = (Path(root).expanduser() if root is not None
                     else self.roots[0] if self.roots else Path.cwd())

    def generate(self, prompt: str, seed: int) -> MotionClip:
        """The clip in the file ``prompt`` names; in a folder, file number ``seed % count``."""
        path, picked = self._pick(prompt, seed)
        fd = _open_regular(path, self._refusal(prompt))
        try:
            if path.suffix.lower() == ".npy":
                joints_yup, note = _load_npy(path, fd)
            else:
                joints_yup, note = _load_bvh(path, fd)
        finally:
            os.close(fd)
        try:
            bounds.check_candidate_header(FPS, joints_yup.shape[0])
        except bounds.OutOfBounds as e:
            raise GenerationError(f"{path.name}: {e}") from None
        joints, mirrored = _to_contract(joints_yup)
        drift, ballistic = _floor_drift_and_flight(joints, FPS)
        notes = [picked, note] if picked else [note]
        if mirrored:
            notes.append("the skeleton was mirrored (toes pointed backwards for its left and "
                         "right): reflected left-right")
        notes.append(f"grounded on frame 0; floor drift {drift * 100:+.1f} cm (lowest foot joint, "
                     f"last {FLOOR_WINDOW_S:g} s vs first {FLOOR_WINDOW_S:g} s)")
        return MotionClip(joints=joints, fps=FPS, generator=self.name, seed=seed,
                          note="; ".join(notes), ballistic=ballistic)

    def _refusal(self, prompt: str) -> GenerationError:
        """The one reason for every path refused: the same whether it exists or not."""
        if not self.roots:
            return GenerationError("the file backend serves no files: no folder is configured "
                                   "(generator parameters file_roots / file_root)")
        return GenerationError(
            f"{prompt.strip()[:200]!r} names no {' or '.join(SUPPORTED_SUFFIXES)} file (or "
            f"folder of them) that the file backend serves: it serves regular files inside "
            f"{', '.join(str(r) for r in self.roots)} (generator parameter file_roots), named "
            f"absolute or relative to {self.root}")

    def _inside_roots(self, real: Path) -> bool:
        return any(real == r or r in real.parents for r in self.roots)

    def _servable(self, path: Path) -> tuple[Path, int] | None:
        """(resolved path, st_mode) if ``path`` resolves inside a root and exists, else None.

        Only resolves and stats: nothing is opened."""
        real = Path(os.path.realpath(path))
        if not self._inside_roots(real):
            return None
        try:
            return real, os.stat(real).st_mode
        except (OSError, ValueError):
            return None

    def _pick(self, prompt: str, seed: int) -> tuple[Path, str]:
        """The file to load and, for a folder, a note saying which one the seed chose."""
        text = prompt.strip()
        if not text:
            raise GenerationError("empty prompt: the file backend's prompt names a "
                                  f"{' or '.join(SUPPORTED_SUFFIXES)} file or a folder of them")
        refusal = self._refusal(prompt)
        if not self.roots or "\0" in text:
            raise refusal
        path = Path(text).expanduser()
        if not path.is_absolute():
            path = self.root / path
        found = self._servable(path)
        if found is None:
            raise refusal
        real, mode = found
        if stat.S_ISREG(mode) and real.suffix.lower() in SUPPORTED_SUFFIXES:
            return real, ""
        if not stat.S_ISDIR(mode):
            raise refusal
        files = []
        for entry in sorted(real.iterdir()):
            if entry.suffix.lower() not in SUPPORTED_SUFFIXES:
                continue
            item = self._servable(entry)
            if item is not None and stat.S_ISREG(item[1]):
                files.append(item[0])
        if not files:
            raise GenerationError(f"folder {real} holds no {' or '.join(SUPPORTED_SUFFIXES)} "
                                  "files to choose from")
        index = seed % len(files)
        return files[index], f"{files[index].name} is file {index + 1} of {len(files)} in {real}"


def _open_regular(path: Path, refusal: GenerationError) -> int:
    """A read-only descriptor of the regular file ``path``, opened without blocking (FIFOs,
    devices) and without following a last link (swapped in after the check); else ``refusal``."""
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        raise refusal from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise refusal
    if info.st_size > MAX_FILE_BYTES:
        os.close(fd)
        raise GenerationError(f"{path.name}: {info.st_size / 2**20:.0f} MiB; the file backend "
                              f"reads files up to {MAX_FILE_BYTES // 2**20} MiB")
    os.set_blocking(fd, True)
    return fd


def _npy_header(path: Path, f) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from a .npy header, without reading the array; GenerationError if the
    header is bad or declares more than ``MAX_NPY_ELEMENTS`` elements."""
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"format version {version[0]}.{version[1]} is not read here")
    except ValueError as e:
        raise GenerationError(f"{path}: not a readable .npy array ({e})") from e
    count = math.prod(shape)
    if count > MAX_NPY_ELEMENTS:
        raise GenerationError(
            f"{path.name}: its header declares an array of shape {tuple(shape)} "
            f"({count * dtype.itemsize / 1e9:.3g} GB); the file backend loads at most "
            f"{MAX_NPY_ELEMENTS} elements ({bounds.MAX_DURATION_S:g} s of {NUM_JOINTS} joints at "
            f"{FPS:g} fps)")
    return tuple(shape), dtype


def _load_npy(path: Path, fd: int) -> tuple[np.ndarray, str]:
    """(T, 22, 3) m, Y-up HumanML3D joints from the .npy file open as ``fd``, and a note."""
    f = os.fdopen(os.dup(fd), "rb")
    try:
        _npy_header(path, f)
        f.seek(0)
        joints = np.load(f, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise GenerationError(f"{path}: not a readable .npy array ({e})") from e
    finally:
        f.close()
    if joints.ndim == 2 and joints.shape[1] == 263:
        raise GenerationError(f"{path}: found shape {joints.shape}, HumanML3D's 263-d features "
                              f"(new_joint_vecs); expected joint positions (T, {NUM_JOINTS}, 3) "
                              "(new_joints)")
    if not np.issubdtype(joints.dtype, np.number):
        raise GenerationError(f"{path}: array of {joints.dtype}, expected numbers")
    try:
        validate(joints)
    except ValueError as e:
        raise GenerationError(f"{path}: {e}") from e
    return joints.astype(np.float64), (f"HumanML3D joints {path.name}, {joints.shape[0]} frames "
                                       f"at {FPS:g} fps, Y-up -> Z-up")


@dataclass
class _Skeleton:
    """A BVH hierarchy: joint names, parent indices and offsets (file units), in file order."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3) file units, each joint's origin in its parent's frame

    def index(self) -> dict[str, int]:
        return {_key(n): i for i, n in enumerate(self.names)}

    def path(self, ancestor: int, joint: int) -> list[int]:
        """Joints from ``ancestor`` (excluded) down to ``joint`` (included); [] if not below it."""
        chain = []
        while joint != ancestor:
            if joint < 0:
                return []
            chain.append(joint)
            joint = self.parents[joint]
        return chain[::-1]

    def chain_length(self, ancestor: int, joint: int) -> float:
        """File units, summed bone lengths from ``ancestor`` to ``joint``."""
        return float(sum(np.linalg.norm(self.offsets[j]) for j in self.path(ancestor, joint)))


def _load_bvh(path: Path, fd: int) -> tuple[np.ndarray, str]:
    """(T, 22, 3) m, Y-up joints at 20 fps from the BVH file open as ``fd``, and a note."""
    # pybvh reads a path ending in .bvh, not a descriptor: it reopens the resolved path that
    # ``fd`` showed to be a regular file (held open meanwhile).
    try:
        bvh = pybvh.read_bvh_file(path, world_up="+y")  # BVH convention: Y up
        joint_nodes = [n for n in bvh.nodes if not n.is_end_site()]
        names = [n.name for n in joint_nodes]
        node_row = {id(n): i for i, n in enumerate(joint_nodes)}
        skel = _Skeleton(names=names,
                         parents=[node_row[id(n.parent)] if n.parent is not None else -1
                                  for n in joint_nodes],
                         offsets=np.array([n.offset for n in joint_nodes], dtype=np.float64))
        frame_time = float(bvh.frame_time)
        angles = np.asarray(bvh.joint_angles, dtype=np.float64)  # (F, J, 3) rad
        rest_frame = _is_rest_frame(angles)
        if rest_frame:
            bvh = bvh[1:]
        positions = np.asarray(bvh.joint_positions(), dtype=np.float64)  # (F, J, 3) units
    except Exception as e:  # the parser's errors (ValueError, IndexError, ...) mean a bad file
        raise GenerationError(f"{path}: corrupt or unsupported BVH ({type(e).__name__}: {e})") \
            from e
    if not frame_time > 0 or not math.isfinite(frame_time):
        raise GenerationError(f"{path}: BVH frame time {frame_time} is not a positive number")
    if positions.shape[0] < 2:
        raise GenerationError(f"{path}: BVH has {positions.shape[0]} motion frame(s)"
                              f"{' after dropping the rest-pose frame 0' if rest_frame else ''};"
                              " a clip needs at least 2")
    weights, mapping, skeleton_kind = _map_skeleton(skel, path)
    unit_name, unit_m, leg_m = _detect_unit(skel, mapping, path)
    joints = np.einsum("kj,fjd->fkd", weights, positions) * unit_m  # (F, 22, 3) m
    if not np.isfinite(joints).all():
        raise GenerationError(f"{path}: BVH motion contains NaN or inf")
    _check_y_up(skel, weights, path)
    source_fps = 1.0 / frame_time
    joints = _resample(joints, frame_time, 1.0 / FPS)
    try:
        validate(joints)
    except ValueError as e:
        raise GenerationError(f"{path}: {e}") from e
    dropped = "dropped the rest-pose frame 0, " if rest_frame else ""
    note = (f"{skeleton_kind} BVH {path.name}: {dropped}{positions.shape[0]} frames at "
            f"{source_fps:.4g} fps -> {joints.shape[0]} at {FPS:g} fps, scale {unit_m:.6g} m/unit "
            f"({unit_name}; leg {leg_m:.3f} m), Y-up -> Z-up")
    return joints, note


def _is_rest_frame(angles: np.ndarray) -> bool:
    """Whether frame 0 of (F, J, 3) rad joint angles is a rest pose, not motion.

    CMU's conversion (cgspeed) starts each file with its skeleton's rest pose: all rotations
    zero except a few whole-degree ones that straighten the limbs (-21, 21, -16, ...). Captured
    angles are never all whole degrees, so "every angle of frame 0 is a whole number of degrees"
    (zero included) marks such a frame.
    """
    if angles.shape[0] < 2:
        return False
    degrees = np.degrees(angles[0])
    return bool(np.all(np.abs(degrees - np.round(degrees)) < 1e-6))


def _map_skeleton(skel: _Skeleton, path: Path) -> tuple[np.ndarray, dict[str, int], str]:
    """(22, J) weights making each HumanML3D joint a blend of BVH joint positions.

    Limbs, pelvis and head come by name (``_LIMB_ALIASES``); the spine and the neck from the
    hierarchy, because skeletons differ most there:

    * spine3 is the joint the collars branch from (CMU: Spine1, where the collars sit as in
      SMPL); spine1 and spine2 come from the joints between the pelvis and spine3, skipping
      those with a zero OFFSET, which sit on their parent (CMU's LowerBack sits on Hips). CMU
      has two (Spine, Spine1): spine1 = Spine, spine2 = the midpoint of Spine and Spine1.
    * neck: the first joint above spine3 with a non-zero OFFSET. CMU's Neck has OFFSET 0 (it
      is Spine1's point), so neck = Neck1, mid-neck, like SMPL's neck; head = Head (the skull's
      base, like SMPL's head joint).
    * a collar with OFFSET 0 (CMU's LeftShoulder sits on Spine1) is put half-way along its
      bone, between it and the shoulder (LeftArm), so the collar bones are not zero-length.

    A blend of two joints on one bone stays on that bone, so the mapped skeleton is rigid.
    Returns the weights, the BVH joint index of each mapped name, and the skeleton's kind.
    """
    index = skel.index()
    zero = 1e-6 * max(float(np.abs(skel.offsets).max()), 1e-12)
    found: dict[str, int] = {}
    missing: list[str] = []

    def resolve(target: str, aliases: tuple[str, ...]) -> None:
        for alias in aliases:
            if _key(alias) in index:
                found[target] = index[_key(alias)]
                return
        missing.append(f"{target} ({' / '.join(aliases)})")

    for target, aliases in _CENTRE_ALIASES.items():
        resolve(target, aliases)
    for left in (True, False):
        for limb in _LIMB_ALIASES:
            resolve(f"{'left' if left else 'right'}_{limb}", _limb_aliases(limb, left))
    if missing:
        raise GenerationError(f"{path}: the BVH skeleton lacks joints for HumanML3D "
                              f"{', '.join(missing)}; its joints are {', '.join(skel.names)}")

    pelvis = found["pelvis"]
    spine3 = _common_ancestor(skel, found["left_collar"], found["right_collar"])
    spine = [j for j in skel.path(pelvis, spine3) if np.linalg.norm(skel.offsets[j]) > zero]
    head_path = skel.path(spine3, found["head"])
    if not spine or not head_path:
        raise GenerationError(f"{path}: the BVH skeleton has no spine between its pelvis "
                              f"({skel.names[pelvis]}), its collars and its head")
    neck_joints = [j for j in head_path[:-1] if np.linalg.norm(skel.offsets[j]) > zero]

    w = np.zeros((NUM_JOINTS, len(skel.names)))
    row = {n: i for i, n in enumerate(JOINT_NAMES)}

    def put(target: str, *blend: tuple[int, float]) -> None:
        for j, weight in blend:
            w[row[target], j] += weight

    put("pelvis", (pelvis, 1.0))
    put("head", (found["head"], 1.0))
    for side in ("left", "right"):
        for limb in ("hip", "knee", "ankle", "foot", "shoulder", "elbow", "wrist"):
            put(f"{side}_{limb}", (found[f"{side}_{limb}"], 1.0))
        collar, shoulder = found[f"{side}_collar"], found[f"{side}_shoulder"]
        if np.linalg.norm(skel.offsets[collar]) > zero:
            put(f"{side}_collar", (collar, 1.0))
        else:  # the collar sits on spine3: use the middle of the clavicle
            put(f"{side}_collar", (collar, 0.5), (shoulder, 0.5))
    if len(spine) >= 3:
        put("spine1", (spine[0], 1.0))
        put("spine2", (spine[len(spine) // 2], 1.0))
    elif len(spine) == 2:
        put("spine1", (spine[0], 1.0))
        put("spine2", (spine[0], 0.5), (spine[1], 0.5))
    else:  # one spine joint: thirds of the pelvis -> spine3 bone
        put("spine1", (pelvis, 2 / 3), (spine3, 1 / 3))
        put("spine2", (pelvis, 1 / 3), (spine3, 2 / 3))
    put("spine3", (spine3, 1.0))
    if neck_joints:
        put("neck", (neck_joints[0], 1.0))
    else:
        put("neck", (spine3, 0.5), (found["head"], 0.5))
    keys = set(index)
    kind = "CMU-skeleton" if {"lowerback", "neck1", "lhipjoint"} <= keys else "alias-matched"
    return w, found, kind


def _common_ancestor(skel: _Skeleton, a: int, b: int) -> int:
    """The lowest joint that is a proper ancestor of both ``a`` and ``b``."""
    above_a = set()
    j = skel.parents[a]
    while j >= 0:
        above_a.add(j)
        j = skel.parents[j]
    j = skel.parents[b]
    while j >= 0 and j not in above_a:
        j = skel.parents[j]
    return j


def _detect_unit(skel: _Skeleton, found: dict[str, int], path: Path) -> tuple[str, float, float]:
    """(unit name, m per unit, leg length in m) from the hip -> knee -> ankle bone lengths."""
    legs = [skel.chain_length(found[f"{s}_hip"], found[f"{s}_knee"])
            + skel.chain_length(found[f"{s}_knee"], found[f"{s}_ankle"]) for s in ("left", "right")]
    leg_units = float(np.mean(legs))
    if not leg_units > 0:
        raise GenerationError(f"{path}: the BVH legs have zero length (hip -> knee -> ankle)")
    name, size = min(UNIT_SIZES.items(),
                     key=lambda kv: abs(math.log(leg_units * kv[1] / TYPICAL_LEG_M)))
    leg_m = leg_units * size
    if not HUMAN_LEG_RANGE_M[0] <= leg_m <= HUMAN_LEG_RANGE_M[1]:
        raise GenerationError(
            f"{path}: cannot tell the BVH's units: its leg is {leg_units:.4g} units long, which "
            f"no unit ({', '.join(UNIT_SIZES)}) makes a human's "
            f"{HUMAN_LEG_RANGE_M[0]}..{HUMAN_LEG_RANGE_M[1]} m")
    return name, size, leg_m


def _check_y_up(skel: _Skeleton, weights: np.ndarray, path: Path) -> None:
    """Refuse a skeleton whose rest pose (OFFSETs) does not stand along +Y (BVH's up)."""
    rest = np.zeros_like(skel.offsets)
    for j, p in enumerate(skel.parents):  # parents come before children in a BVH
        rest[j] = skel.offsets[j] + (rest[p] if p >= 0 else 0.0)
    up = weights[HEAD] @ rest - weights[PELVIS] @ rest
    if not (up[1] > 0 and abs(up[1]) >= np.abs(up).max()):
        raise GenerationError(f"{path}: the BVH skeleton's head is not above its pelvis along "
                              f"+Y in the rest pose (head - pelvis = {np.round(up, 3).tolist()}"
                              "); the file backend reads Y-up BVH only")


def _resample(joints: np.ndarray, dt_in: float, dt_out: float) -> np.ndarray:
    """(F, 22, 3) frames dt_in s apart -> frames dt_out s apart over the same span, linearly.

    Frame k of the output is at time k * dt_out from the first input frame; the last output
    frame is the last that falls within the input (an exact multiple, e.g. 120 -> 20 fps,
    just takes every 6th frame).
    """
    span = (joints.shape[0] - 1) * dt_in
    count = int(math.floor(span / dt_out + 1e-6)) + 1
    at = np.arange(count) * (dt_out / dt_in)  # fractional input frame of each output frame
    i0 = np.clip(np.floor(at + 1e-9).astype(int), 0, joints.shape[0] - 1)
    i1 = np.minimum(i0 + 1, joints.shape[0] - 1)
    frac = np.clip(at - i0, 0.0, 1.0)[:, None, None]
    return joints[i0] * (1.0 - frac) + joints[i1] * frac


def _to_contract(joints_yup: np.ndarray) -> tuple[np.ndarray, bool]:
    """(T, 22, 3) Y-up joints -> the contract (Z-up, facing +X, grounded), and if mirrored.

    A right-handed human's toes point the way "left x up" does (left = left hip - right hip);
    a mirrored file's point the other way, for most frames. Such a clip is reflected left-right
    (any reflection does; normalize then turns it to face +X).
    """
    joints = yup_to_zup(joints_yup)
    left = joints[:, L_HIP] - joints[:, R_HIP]
    forward = np.cross(left, np.array([0.0, 0.0, 1.0]))
    toes = (joints[:, L_FOOT] - joints[:, L_ANKLE]) + (joints[:, R_FOOT] - joints[:, R_ANKLE])
    mirrored = bool(np.median(np.sum((forward * toes)[:, :2], axis=1)) < 0)
    if mirrored:
        joints = joints * np.array([1.0, -1.0, 1.0])
    return normalize(joints), mirrored


def _floor_drift_and_flight(joints: np.ndarray, fps: float) -> tuple[float, np.ndarray]:
    """(m, floor height change from the first to the last window; (T,) bool both feet up).

    Captured floors are not level (the feet of CMU 07_01 rise 5.5 cm over its walk): the floor is
    taken as the lowest foot joint within the first and within the last ``FLOOR_WINDOW_S`` and is
    interpolated linearly in between; a frame is ballistic when each foot's lowest joint is more
    than ``s3.humanml3d.FLIGHT_HEIGHT_M`` above it.
    """
    t = joints.shape[0]
    window = max(1, min(int(round(FLOOR_WINDOW_S * fps)), t // 2))
    feet_z = joints[:, list(FOOT_JOINTS), 2]
    start, end = float(feet_z[:window].min()), float(feet_z[-window:].min())
    floor = np.linspace(start, end, t) if t > 1 else np.array([start])
    return end - start, both_feet_off_ground(joints, floor)


__all__ = ["FileBackend", "MAX_FILE_BYTES", "MAX_NPY_ELEMENTS", "SUPPORTED_SUFFIXES", "UNIT_SIZES"]
