"""Benchmark: how far retargeted references start from the G1's default stance, and fidelity.

Run: ./s3 python benchmarks/start_deviation_bench.py [--seeds N] [--captions K]
(or /tmp/s3/run.sh python benchmarks/start_deviation_bench.py).

Start deviation is the verdict's figure (``s3.criteria``): the L2 norm over the 29 joints of
the reference's first frame minus ``s3.g1_spec.DEFAULT_STANCE``, rad; a PASS needs it at most
``GATE_START_DEVIATION``. For each retargeter and source set (the procedural generator on every
caption of ``benchmarks/captions.txt`` with several seeds, and the real CMU captures in
../shared/data/cmu when present) it prints the median, quartiles and the fraction at or below
the gate, the mean per-joint deviation of the first frame (which joints make it), and the
retargeting fidelity of the whole clips: the mean angle between each source limb segment and
the robot's (``s3.retarget.quality.limb_direction_errors``, deg), over all frames and over the
"moving" ones only: segments the source points more than ``MOVING`` away from straight down
(an arm raised, a leg swung or folded), which the stance pull must leave to the source.

The direction retargeter runs twice: as it was before the stance pull (``stance_cost`` 0,
``torso_cost`` 2) and as configured. "torso err" is the mean angle between the robot torso's up
axis and the source's spine1 -> neck, deg.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np

from s3 import g1_spec
from s3.criteria import GATE_START_DEVIATION
from s3.g1_model import load_g1
from s3 import humanml3d as hm
from s3.humanml3d import MotionClip

from s3.generation import make_backend
from s3.retarget.direction_matching import (SEGMENTS, DirectionMatchingConfig,
                                            DirectionMatchingRetargeter)
from s3.retarget.position_matching import PositionMatchingRetargeter
from s3.retarget.quality import limb_direction_errors, robot_configurations

HERE = Path(__file__).resolve().parent
CMU = HERE.parents[1] / "shared" / "data" / "cmu"
SPINE1 = hm.JOINT_NAMES.index("spine1")
MOVING = np.radians(45.0)
"""rad, how far from pointing straight down a source limb segment counts as moving."""


def moving_mask(joints: np.ndarray) -> np.ndarray:
    """(T, 8) bool: source SEGMENTS more than MOVING from pointing down (raised, swung, folded)."""
    dirs = np.stack([joints[:, c] - joints[:, p] for _, _, p, c in SEGMENTS], 1)
    down = -dirs[..., 2] / np.linalg.norm(dirs, axis=-1)
    return np.arccos(np.clip(down, -1.0, 1.0)) > MOVING


def torso_errors(g1, ref, joints: np.ndarray, fps: float) -> np.ndarray:
    """(T_src,) deg, angle between the robot torso's up axis and the source spine1 -> neck."""
    qs = robot_configurations(ref, fps)
    n = min(qs.shape[0], joints.shape[0])
    torso = mujoco.mj_name2id(g1.model, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
    data = g1.make_data()
    up = np.empty((n, 3))
    for t in range(n):
        data.qpos[:] = qs[t]
        mujoco.mj_kinematics(g1.model, data)
        up[t] = data.xmat[torso].reshape(3, 3)[:, 2]
    src = joints[:n, hm.NECK] - joints[:n, SPINE1]
    cos = np.sum(up * src, axis=1) / np.linalg.norm(src, axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def sources(seeds: int, captions: int) -> dict[str, list[tuple[str, MotionClip]]]:
    """Source sets by name: (label, clip) for every procedural caption x seed and CMU clip."""
    prompts = [line.strip() for line in (HERE / "captions.txt").read_text().splitlines()
               if line.strip()][:captions]
    gen = make_backend("procedural")
    out = {"procedural": [(f"{p} #{s}", gen.generate(p, s)) for p in prompts for s in range(seeds)]}
    if CMU.is_dir():
        files = make_backend("file", root=CMU)
        out["cmu"] = [(f.stem, files.generate(str(f), 0)) for f in sorted(CMU.glob("*.bvh"))]
    else:
        print(f"({CMU} is absent: no CMU rows)")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per procedural caption")
    parser.add_argument("--captions", type=int, default=1000, help="first K captions only")
    args = parser.parse_args()
    g1 = load_g1()
    sets = sources(args.seeds, args.captions)
    print(f"start deviation (rad, L2 over 29 joints of the first frame vs DEFAULT_STANCE); "
          f"gate {GATE_START_DEVIATION} rad")
    print(f"{'retargeter':18s} {'source':10s} {'n':>4s} {'median':>7s} {'q25':>6s} {'q75':>6s} "
          f"{'<=gate':>7s} {'limb err':>9s} {'moving':>7s} {'torso err':>9s} {'CPU/clip':>9s}")
    worst: dict[tuple[str, str], np.ndarray] = {}
    retargeters = {
        "direction, before": DirectionMatchingRetargeter(
            g1, DirectionMatchingConfig(stance_cost=0.0, torso_cost=2.0)),
        "direction": DirectionMatchingRetargeter(g1),
        "position": PositionMatchingRetargeter(g1)}
    for name, retargeter in retargeters.items():
        for source, clips in sets.items():
            devs, errs, per_joint, moving, torso = [], [], [], [], []
            t0 = time.process_time()
            for _, clip in clips:
                ref = retargeter.retarget(clip)
                d = ref.joint_pos[0] - g1_spec.DEFAULT_STANCE
                devs.append(float(np.linalg.norm(d)))
                per_joint.append(d)
                err = np.degrees(limb_direction_errors(g1, ref, clip.joints, clip.fps))
                errs.append(float(err.mean()))
                moving.append(err[moving_mask(clip.joints[:err.shape[0]])])
                torso.append(torso_errors(g1, ref, clip.joints, clip.fps).mean())
            cpu = (time.process_time() - t0) / len(clips)
            devs_a = np.array(devs)
            q25, med, q75 = np.percentile(devs_a, [25, 50, 75])
            print(f"{name:18s} {source:10s} {len(devs):4d} {med:7.3f} {q25:6.3f} {q75:6.3f} "
                  f"{np.mean(devs_a <= GATE_START_DEVIATION):7.0%} {np.mean(errs):5.2f} deg "
                  f"{np.concatenate(moving).mean():5.2f} {np.mean(torso):7.2f} deg {cpu:6.2f} s")
            worst[(name, source)] = np.mean(per_joint, axis=0)
            if source == "cmu":
                print("    " + ", ".join(f"{label} {d:.2f}" for (label, _), d in zip(clips, devs)))
    print("\nmean first-frame deviation per joint (rad, reference - stance), joints above 0.08:")
    for (name, source), mean in worst.items():
        big = [f"{g1_spec.JOINT_NAMES[i].removesuffix('_joint')} {mean[i]:+.2f}"
               for i in np.flatnonzero(np.abs(mean) > 0.08)]
        print(f"  {name:18s} {source:10s} " + (", ".join(big) or "none"))


if __name__ == "__main__":
    main()
