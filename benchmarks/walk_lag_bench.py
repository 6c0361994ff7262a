"""Where a walk's base error comes from (issue 13): the lag of ``wbc`` along a walking clip.

Run: ./s3 bench walk_lag [--pictures DIR] [NAME=VALUE ...] [NAME-FILTER ...]
For every walking reference of the verdict benchmark (the suite's walks and, beside ../shared,
the CMU captures, both retargeters; ``NAME-FILTER`` picks by substring, default the CMU 07_01
walk) one ``wbc`` rollout with the stance blends, under ``WBCConfig`` with the given overrides
(``w_com_xy=1000``, ``capture_lead=0.08``, ...). Printed every 0.5 s from the clip's first
frame to 2 s past its end: the horizontal base error (m) and the robot's speed over the next
0.5 s against the reference's (m/s), then where it fell. So the error splits into the start
(the clip begins mid-stride after a standing blend-in), the cruise (a robot slower than its
reference) and the stop (the standing blend-out halts the reference within a frame).
``--pictures DIR`` draws each rollout as the verdict benchmark does.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from s3.g1_model import load_g1
from s3.policies.wbc import WBCConfig, WBCPolicy
from s3.rollout import RolloutResult, rollout_batch

from verdict_bench import cmu_references, pictures_option, suite, travel_picture

STEP_S = 0.5
"""s, the interval of the printed samples and of each speed."""
AFTER_S = 2.0
"""s printed past the clip's end."""
DEFAULT_FILTER = "07_01"


def overrides(args: list[str]) -> dict[str, float | int | bool]:
    """``WBCConfig`` fields from NAME=VALUE arguments (numbers and true/false, as the field)."""
    defaults = WBCConfig()
    out: dict[str, float | int | bool] = {}
    for arg in args:
        name, value = arg.split("=", 1)
        kind = type(getattr(defaults, name, None))
        if kind not in (float, int, bool):
            raise SystemExit(f"{name} is not a number or true/false field of WBCConfig")
        try:
            if kind is bool:
                if value.lower() not in ("true", "false"):
                    raise ValueError(value)
                out[name] = value.lower() == "true"
            else:
                out[name] = kind(value)
        except ValueError:
            raise SystemExit(f"{name}={value}: {name} takes a {kind.__name__}") from None
    return out


def lag_samples(res: RolloutResult) -> list[str]:
    """'t e v_robot/v_ref' every ``STEP_S`` s from the clip's first frame."""
    phase = res.timeline.phase
    fps = res.timeline.reference.fps
    ran = res.achieved_base_pos.shape[0]
    clip = np.flatnonzero(phase == 1)
    ref_xy = res.timeline.reference.base_pos[:ran, :2]
    robot_xy = res.achieved_base_pos[:, :2]
    error = np.linalg.norm(ref_xy - robot_xy, axis=1)
    step = int(round(STEP_S * fps))
    out = []
    for k in range(int(clip[0]), min(ran - 1, int(clip[-1]) + int(AFTER_S * fps)), step):
        k2 = min(k + step, ran - 1)
        dt = (k2 - k) / fps
        v_robot = np.linalg.norm(robot_xy[k2] - robot_xy[k]) / dt
        v_ref = np.linalg.norm(ref_xy[k2] - ref_xy[k]) / dt
        out.append(f"{(k - clip[0]) / fps:4.1f} s  e {error[k]:.2f}  v {v_robot:.2f}/{v_ref:.2f}")
    return out


def main() -> None:
    args = sys.argv[1:]
    pictures = pictures_option(args)
    config = dataclasses.replace(WBCConfig(), **overrides([a for a in args if "=" in a]))
    only = [a for a in args if "=" not in a] or [DEFAULT_FILTER]
    g1 = load_g1()
    policy = WBCPolicy(g1, config)
    refs = [(n, r) for n, r in list(suite(g1)) + cmu_references(g1) if any(o in n for o in only)]
    for name, ref in refs:
        res = rollout_batch(g1, policy, [ref])[0]
        v = res.verdict
        clip_s = np.count_nonzero(res.timeline.phase == 1) / ref.fps
        ending = ("upright" if v.upright else f"fell in {v.failed_part} at {v.time_of_fall:.1f} s")
        print(f"{name}: clip {clip_s:.1f} s, {ending}, base error max {v.base_error_max:.2f} m")
        for line in lag_samples(res):
            print(f"    {line}")
        if pictures is not None:
            travel_picture(g1, name, res, pictures)


if __name__ == "__main__":
    main()
