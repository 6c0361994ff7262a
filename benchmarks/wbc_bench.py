"""Benchmark of the ``wbc`` whole-body controller against the naive ``pd`` policy (issues 6, 13).

Run: ./s3 bench wbc [--legacy] [--no-pd] [name filter ...]
For each reference of a fixed suite (built here, deterministic), the procedural locomotion
candidates and the real CMU captures in ../shared/data/cmu (direction and position matching;
skipped with a note when absent), it rolls out ``wbc`` and ``pd`` (stance blends included, as the
verifier does) and prints upright, tracked, e (rad, mean joint error over the clip), the base
error (m, horizontal pelvis distance to the reference, mean / max), travel achieved / asked (m),
the controller's clock lag at the end (s), CPU seconds per rollout and the number of ticks whose
QP failed. ``--legacy``: also the older design of ``wbc`` (weight-share CoM target, capture
steps, lift-off gate with clock pause, the contact schedule over the clip's lowest sole) beside
the current one, for before/after comparisons.

Upper-body and squat references are synthetic (default stance plus cosine profiles, base height
from forward kinematics so the soles stay on the floor); locomotion, bending and jumping come
from the project's procedural generator and direction-matching retargeter, with walking
re-timed to the requested mean forward speed and cut to 5 s.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from s3.g1_model import load_g1

from s3.policies.pd import PDPolicy
from s3.policies.wbc import WBCConfig, WBCPolicy
from s3.rollout import rollout_batch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "helpers"))
from reference_suite import CMU_CLIPS, cmu_capture, procedural, suite  # noqa: E402

LEGACY = WBCConfig(planner=False, schedule=None)


def references(g1) -> list[tuple[str, object]]:
    rows = list(suite(g1)) + [(f"proc {n}", r) for n, r in procedural(g1)]
    for clip in CMU_CLIPS:
        for method in ("direction", "position"):
            try:
                rows.append((f"cmu {clip} {method[:3]}", cmu_capture(g1, clip, method)))
            except FileNotFoundError as e:
                print(f"(skipped the CMU captures: {e})")
                return rows
    return rows


def cell(res, policy) -> str:
    v = res.verdict
    travel = f"{v.travel_achieved:4.2f}/{v.travel_asked:4.2f}"
    out = (f"{str(v.upright):>5} {str(v.tracked):>5} {v.tracking_error:5.3f} "
           f"{v.base_error_mean:4.2f}/{v.base_error_max:4.2f} {travel:>9} "
           f"{res.reference_lag:4.2f} {res.cpu_seconds:4.2f}")
    if isinstance(policy, WBCPolicy):
        out += f" {int(policy.infeasible_count[0]):>3}"
    return out


def main() -> None:
    args = sys.argv[1:]
    legacy, with_pd = "--legacy" in args, "--no-pd" not in args
    only = [a for a in args if not a.startswith("--")]
    g1 = load_g1()
    rows = [(n, r) for n, r in references(g1) if not only or any(o in n for o in only)]
    columns = "   up   trk     e  base m/max  travel m  lag   cpu"
    header = f"{'reference':<34} | wbc:{columns} qpf"
    if legacy:
        header += f" | wbc (legacy):{columns} qpf"
    if with_pd:
        header += f" | pd:{columns}"
    print(header)
    for name, ref in rows:
        policies = [WBCPolicy(g1)] + ([WBCPolicy(g1, LEGACY)] if legacy else []) + \
                   ([PDPolicy()] if with_pd else [])
        cells = [cell(rollout_batch(g1, p, [ref])[0], p) for p in policies]
        print(f"{name:<34} | " + " | ".join(cells), flush=True)
    print("e: rad, mean joint error over the clip (over all frames when the robot fell before "
          "the clip); base: m, horizontal pelvis error to the reference, mean/max over what ran; "
          "travel: m, horizontal pelvis path achieved/asked from the clip's first to last frame; "
          "lag: s the controller's reference clock is behind at the end; cpu: s CPU per rollout "
          "incl. the 3 s blend-in and 2 s blend-out; qpf: ticks whose QP failed")


if __name__ == "__main__":
    t0 = time.process_time()
    main()
    print(f"total CPU {time.process_time() - t0:.1f} s")
