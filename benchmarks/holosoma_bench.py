"""Benchmark of Amazon FAR's trained G1 policies (holosoma-inference wheel) in S3's sim (issue 13).

Run: ./s3 bench holosoma (pictures: python benchmarks/holosoma_bench.py --pictures DIR)
Dance: the whole-body tracker's embedded clip (131.5 s), rolled out with the verifier's stance
blends under the trained tracker (PPO file; the FastSAC file's row shows where it breaks) and
under S3's weight-free ``wbc`` on the same reference (the trained tracker's observation has
no base position, so its pelvis drifts open-loop): upright, tracked, e (rad, mean joint error
over the clip), base error (m, horizontal pelvis, mean / max), heading error max (deg), CPU s
per rollout. Walk and turn: the locomotion policies (FastSAC, PPO) commanded from a reference
whose pelvis moves at 0.5 m/s forward, or turns at 0.5 rad/s in place, for 10 s: distance,
speed and heading drift over the clip, yaw achieved, upright. With ``--pictures DIR`` it writes
the dance (robot above the reference, 8 instants) and the walk (start, middle, end).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from s3 import criteria
from s3.g1_model import load_g1
from s3.render import render_pose_rows, render_travel

from s3.policies.holosoma_loco import HolosomaLocoPolicy, velocity_reference
from s3.policies.holosoma_wbt import HolosomaTrackerPolicy
from s3.policies.wbc import WBCPolicy
from s3.rollout import RolloutResult, rollout_batch


def _dance_row(label: str, res: RolloutResult) -> str:
    v = res.verdict
    fell = f"fell {v.time_of_fall:.1f} s ({v.failed_part})" if v.fallen else ""
    return (f"{label:<22} {str(v.upright):>7} {str(v.tracked):>7} {v.tracking_error:6.3f} "
            f"{v.base_error_mean:6.2f} {v.base_error_max:6.2f} "
            f"{np.degrees(v.heading_error_max):6.1f} {res.cpu_seconds:6.1f}  {fell}")


def _clip_span(res: RolloutResult) -> tuple[int, int]:
    clip = np.flatnonzero(res.timeline.phase[:len(res.achieved_base_pos)] == 1)
    return int(clip[0]), int(clip[-1])


def dance(g1, pictures: Path | None) -> None:
    print(f"{'dance (embedded clip)':<22} {'upright':>7} {'tracked':>7} {'e':>6} {'base':>6} "
          f"{'b max':>6} {'hd max':>6} {'cpu':>6}")
    tracker = HolosomaTrackerPolicy("ppo", g1)
    ref = tracker.embedded_reference()
    results = {}
    for label, policy in (("holosoma_wbt (ppo)", tracker),
                          ("holosoma_wbt_fastsac", HolosomaTrackerPolicy("fastsac", g1)),
                          ("wbc", WBCPolicy(g1))):
        # The FastSAC file embeds its own copy of the dance (2 s of stance before and after).
        clip = policy.embedded_reference() if label.endswith("fastsac") else ref
        results[label] = rollout_batch(g1, policy, [clip])[0]
        print(_dance_row(label, results[label]), flush=True)
    print("holosoma_wbt_fastsac: the FastSAC file (no training config in its metadata) at the "
          "wheel's action scale 0.25 effort/kp drifts over and falls while holding its "
          "leading default pose; it is not registered")
    print(f"clip {ref.num_frames} frames, {ref.duration:.1f} s; rollouts include the 3 s "
          "blend-in and 2 s blend-out; base: m horizontal pelvis error, mean over the clip / "
          "max; hd max: deg heading error max; cpu: s CPU per rollout")
    if pictures:
        tl = results["holosoma_wbt (ppo)"].timeline.reference
        for label, name, last in (("holosoma_wbt (ppo)", "dance.png", tl.num_frames - 150),
                                  ("wbc", "dance_wbc.png", len(results["wbc"].achieved_q) - 1)):
            r = results[label]
            k = np.linspace(200, last, 8).astype(int)
            path = render_pose_rows(g1, [
                ("reference (embedded)", tl.joint_pos[k], tl.base_pos[k], tl.base_quat[k]),
                (label, r.achieved_q[k], r.achieved_base_pos[k], r.achieved_base_quat[k])],
                pictures / name)
            print(f"picture: {path} (t = {', '.join(f'{f / 50:.1f}' for f in k)} s)")


def walk(g1, pictures: Path | None) -> None:
    print(f"\n{'locomotion (10 s)':<22} {'upright':>7} {'dist m':>7} {'m/s':>6} {'dy m':>6} "
          f"{'drift':>6} {'yaw':>7} {'rad/s':>6} {'cpu':>5}")
    for variant in ("fastsac", "ppo"):
        for task, command in (("walk 0.5 m/s", (0.5, 0.0, 0.0)), ("turn 0.5 rad/s", (0.0, 0.0, 0.5))):
            policy = HolosomaLocoPolicy(variant)
            ref = velocity_reference(*command, 10.0, g1.nominal_pelvis_height)
            res = rollout_batch(g1, policy, [ref])[0]
            i0, i1 = _clip_span(res)
            p, yaw = res.achieved_base_pos, np.unwrap(criteria.heading(res.achieved_base_quat))
            heading0 = yaw[i0]
            d = p[i1, :2] - p[i0, :2]
            along = d[0] * np.cos(heading0) + d[1] * np.sin(heading0)
            side = -d[0] * np.sin(heading0) + d[1] * np.cos(heading0)
            seconds = (i1 - i0) / ref.fps
            turned = yaw[i1] - yaw[i0]
            drift = np.degrees(turned) if command[2] == 0 else float("nan")
            print(f"{variant + ' ' + task:<22} {str(res.verdict.upright):>7} {along:7.2f} "
                  f"{along / seconds:6.2f} {side:6.2f} {drift:6.1f} {turned:7.2f} "
                  f"{turned / seconds:6.2f} {res.cpu_seconds:5.1f}", flush=True)
            if pictures and variant == "fastsac" and command[0] > 0:
                k = np.array([i0, (i0 + i1) // 2, i1])
                path = render_travel(g1, res.achieved_q[k], p[k], res.achieved_base_quat[k],
                                       f"{variant}, 0.5 m/s asked: t = 0, 5, 10 s; "
                                       f"{along:.2f} m in 10 s", pictures / "walk.png")
                print(f"picture: {path}")
    print("dist: m along the starting heading over the 10 s clip; dy: m sideways; drift: deg "
          "heading change while walking; yaw: rad turned over the clip")


def main() -> None:
    args = sys.argv[1:]
    pictures = Path(args[args.index("--pictures") + 1]) if "--pictures" in args else None
    g1 = load_g1()
    dance(g1, pictures)
    walk(g1, pictures)


if __name__ == "__main__":
    main()
