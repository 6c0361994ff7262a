"""Benchmark of the retargeters: CPU seconds per 5 s clip, and where the time goes.

Run: ./s3 bench retarget
For each retargeter, retargets a set of 5 s clips (procedural walking, waving, squatting,
jumping, and a real CMU walk when ../shared is present) and prints CPU seconds per 5 s of motion
(median over clips), then a cProfile breakdown of one walking clip by function.
"""

from __future__ import annotations

import cProfile
import pstats
import statistics
import time
from pathlib import Path

import numpy as np

from s3.g1_model import load_g1
from s3.humanml3d import MotionClip

from s3.generation import make_backend
from s3.retarget.registry import RETARGETERS, make_retargeter

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
PROMPTS = ["a person walks forward slowly then turns around", "a person waves with the right hand",
           "a person squats twice", "a person jumps forward twice"]


def five_seconds(clip: MotionClip) -> MotionClip:
    """The clip cut or padded (holding its last frame) to exactly 5 s (100 frames at 20 fps)."""
    j = clip.joints[:100]
    if j.shape[0] < 100:
        j = np.concatenate([j, np.repeat(j[-1:], 100 - j.shape[0], axis=0)])
    return MotionClip(joints=j, fps=clip.fps)


def main() -> None:
    g1 = load_g1()
    gen = make_backend("procedural")
    clips = [five_seconds(gen.generate(p, 0)) for p in PROMPTS]
    if SHARED.is_dir():
        clips.append(five_seconds(make_backend("file").generate(str(SHARED / "data/cmu/07_01.bvh"), 0)))
    for name in RETARGETERS:
        try:
            retargeter = make_retargeter(name, g1)
        except ImportError as exc:
            print(f"{name}: not available ({exc})")
            continue
        retargeter.retarget(clips[0])  # warm up
        times = []
        for clip in clips:
            t0 = time.process_time()
            retargeter.retarget(clip)
            times.append(time.process_time() - t0)
        print(f"{name}: {statistics.median(times):.3f} s CPU per 5 s clip (median of {len(times)}; "
              f"min {min(times):.3f}, max {max(times):.3f}); goal 0.3 s")
        profile = cProfile.Profile()
        profile.enable()
        retargeter.retarget(clips[0])
        profile.disable()
        stats = pstats.Stats(profile).sort_stats("tottime")
        total = sum(v[2] for v in stats.stats.values())
        print(f"  where the time goes (one walking clip, {total:.3f} s under the profiler):")
        for (file, _, func), (_, calls, tottime, _, _) in sorted(
                stats.stats.items(), key=lambda kv: -kv[1][2])[:8]:
            print(f"    {tottime / total * 100:5.1f} %  {calls:6d} calls  {Path(file).name}:{func}")


if __name__ == "__main__":
    main()
