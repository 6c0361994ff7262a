"""Benchmark of the verifier's verdicts (issue 13): the wbc suite and the real CMU captures.

Run: ./s3 bench verdict [--pictures DIR] [NAME-FILTER ...]
For every reference (the controller suite of tests/helpers/reference_suite.py and, beside
../shared, the six CMU captures retargeted by both retargeters) and every policy that applies
(``wbc``, ``pd``, and the trained ``holosoma_loco`` when its weights are in the cache), one
rollout with the stance blends, as the verifier runs it. With the holosoma weights the trained
tracker's embedded dance (131.5 s) is one more reference, and ``holosoma_wbt`` runs on it (the
only motion it was trained for). Printed per row: upright, tracked by
the paper's criterion and by the strict one, the paper's gate, e (rad), the horizontal base
error mean/max (m), travel achieved / asked, the policy's reference-clock lag at the end (s),
the start deviation (rad) and CPU seconds per rollout. Then a summary per policy.
Deterministic: the same figures on every run (CPU times aside). ``--pictures DIR``: for every
rollout whose reference travels at least 0.5 m, the reference and the robot at five instants of
the clip from one fixed side camera over a 1 m ruler (DIR/<policy>_<reference>.png), so the
distance walked shows.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from s3.g1_model import G1Model, load_g1
from s3.policies.base import Policy, PolicyError
from s3.policies.registry import make_policy
from s3.render import render_travel
from s3.robot_reference import RobotReference
from s3.generation import make_backend
from s3.retarget.registry import make_retargeter
from s3.rollout import RolloutResult, rollout_batch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "helpers"))
from reference_suite import suite  # noqa: E402

CMU = ROOT.parent / "shared" / "data" / "cmu"
CMU_CLIPS = ("07_01", "09_01", "13_32", "16_27", "111_10", "111_37")
RETARGETERS = ("direction", "position")
POLICIES = ("wbc", "pd", "holosoma_loco", "holosoma_wbt")
DANCE = "holosoma dance (embedded)"
ONLY_ON = {"holosoma_wbt": (DANCE,)}
"""Policies that apply to some references only."""


def cmu_references(g1: G1Model) -> list[tuple[str, RobotReference]]:
    """The CMU captures retargeted by each retargeter (empty without ../shared)."""
    if not CMU.is_dir():
        print(f"(no {CMU}: the real captures are skipped)")
        return []
    backend = make_backend("file", roots=[str(CMU)])
    clips = [(name, backend.generate(str(CMU / f"{name}.bvh"), 0)) for name in CMU_CLIPS]
    rows = []
    for r in RETARGETERS:
        retargeter = make_retargeter(r, g1)
        rows += [(f"cmu {name} {r[:3]}", retargeter.retarget(clip)) for name, clip in clips]
    return rows


def dance_reference(tracker: Policy | None) -> list[tuple[str, RobotReference]]:
    """The trained tracker's embedded clip, when its weights are there."""
    return [] if tracker is None else [(DANCE, tracker.embedded_reference())]


def policies(g1: G1Model) -> list[Policy]:
    out = []
    for name in POLICIES:
        try:
            out.append(make_policy(name, g1=g1))
        except PolicyError as exc:  # a missing asset is reported, not fatal
            print(f"(policy {name} skipped: {exc})")
    return out


def _f(x: float, digits: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def row(name: str, res: RolloutResult) -> str:
    v = res.verdict
    yes = lambda b: "yes" if b else "no"  # noqa: E731
    return (f"{name[:26]:<26} {res.policy:<13} {yes(v.upright):>3} {yes(v.tracked):>4} "
            f"{yes(v.tracked_strict):>6} {v.gate_name:>7} {_f(v.tracking_error, 3):>6} "
            f"{_f(v.base_error_mean):>5} {_f(v.base_error_max):>5} {_f(v.travel_ratio):>6} "
            f"{_f(res.reference_lag, 1):>5} {_f(v.start_deviation):>5} {_f(res.cpu_seconds):>5}"
            + (f"  fell in {v.failed_part} at {v.time_of_fall:.1f} s" if not v.upright else ""))


def travel_picture(g1: G1Model, name: str, res: RolloutResult, folder: Path) -> Path | None:
    """Reference above robot at five clip instants, fixed camera (None: it asks no travel or
    did not reach the clip)."""
    v, clip = res.verdict, np.flatnonzero(res.timeline.phase == 1)
    ran = clip[clip < res.achieved_q.shape[0]]
    if not (v.travel_asked >= 0.5) or ran.size < 2:
        return None
    from PIL import Image
    k = np.linspace(ran[0], ran[-1], 5).astype(int)
    ref = res.timeline.reference
    stem = f"{res.policy}_{name.replace(' ', '_').replace('/', '_')}"
    framing = np.concatenate([ref.base_pos[k], res.achieved_base_pos[k]])
    top = render_travel(g1, ref.joint_pos[k], ref.base_pos[k], ref.base_quat[k],
                        f"reference {name}", folder / f"{stem}_ref.png", framing=framing)
    low = render_travel(g1, res.achieved_q[k], res.achieved_base_pos[k],
                        res.achieved_base_quat[k],
                        f"{res.policy}: travel {v.travel_achieved:.2f} of {v.travel_asked:.2f} m, "
                        f"base error max {v.base_error_max:.2f} m", folder / f"{stem}_robot.png",
                        framing=framing)
    out = folder / f"{stem}.png"
    Image.fromarray(np.concatenate([np.asarray(Image.open(top)), np.asarray(Image.open(low))])
                    ).save(out)
    top.unlink()
    low.unlink()
    return out


def pictures_option(args: list[str]) -> Path | None:
    """The folder of ``--pictures DIR`` (made), removed from ``args``; None without it."""
    if "--pictures" not in args:
        return None
    i = args.index("--pictures")
    if i + 1 == len(args):
        raise SystemExit("--pictures needs a folder")
    folder = Path(args[i + 1])
    folder.mkdir(parents=True, exist_ok=True)
    del args[i:i + 2]
    return folder


def main() -> None:
    g1 = load_g1()
    args = sys.argv[1:]
    pictures = pictures_option(args)
    only = args
    pols = policies(g1)
    tracker = next((p for p in pols if p.name == "holosoma_wbt"), None)
    refs = [(n, r) for n, r in list(suite(g1)) + cmu_references(g1) + dance_reference(tracker)
            if not only or any(o in n for o in only)]
    print(f"{'reference':<26} {'policy':<13} {'up':>3} {'trk':>4} {'strict':>6} {'gate':>7} "
          f"{'e':>6} {'be':>5} {'bemax':>5} {'travel':>6} {'lag':>5} {'start':>5} {'cpu':>5}")
    summary = {}
    for policy in pols:
        for name, ref in refs:
            if policy.name in ONLY_ON and name not in ONLY_ON[policy.name]:
                continue
            res = rollout_batch(g1, policy, [ref])[0]
            print(row(name, res), flush=True)
            if pictures is not None and res.verdict.upright:
                travel_picture(g1, name, res, pictures)
            summary.setdefault(policy.name, []).append(res)
    print()
    for name, results in summary.items():
        v = [r.verdict for r in results]
        cpu = np.array([r.cpu_seconds for r in results])
        print(f"{name}: {len(v)} rollouts, upright {sum(x.upright for x in v)}, tracked "
              f"{sum(x.tracked for x in v)}, strictly tracked {sum(x.tracked_strict for x in v)}, "
              f"PASS {sum(x.gate == 0 for x in v)}; CPU per rollout median {np.median(cpu):.2f} s "
              f"(min {cpu.min():.2f}, max {cpu.max():.2f}; goal 0.3 s)")


if __name__ == "__main__":
    main()
