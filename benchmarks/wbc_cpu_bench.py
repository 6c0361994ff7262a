"""CPU per rollout of the ``wbc`` policy on the verdict benchmark's references (issue 13).

Run: ./s3 bench wbc_cpu [--profile N] [--dump FILE.npz] [--compare FILE.npz] [NAME-FILTER ...]
The references are those of ``benchmarks/verdict_bench.py`` (the controller suite, the CMU
captures under both retargeters beside ../shared, the holosoma dance when its weights are
cached); each is rolled out once under ``wbc`` with the stance blends, as the verifier runs it.
Printed per row: upright, tracked (paper's / strict), the gate, e (rad) and the CPU seconds of
the rollout (``time.process_time``: the machine is shared, wall time is noisy); then the verdict
counts and the CPU median / p90. ``--profile N``: cProfile over all rollouts, the N functions
with the most own time. ``--dump``: the achieved joint and base trajectories, to check with
``--compare`` on a later run that a change of the controller's code left them bit-identical
(or how far they moved).
"""

from __future__ import annotations

import cProfile
import pstats
import sys
from pathlib import Path

import numpy as np

from s3.g1_model import load_g1
from s3.policies.registry import make_policy
from s3.rollout import rollout_batch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from verdict_bench import cmu_references, dance_reference, policies, row, suite  # noqa: E402


def _option(args: list[str], flag: str) -> str | None:
    if flag not in args:
        return None
    i = args.index(flag)
    value = args[i + 1]
    del args[i:i + 2]
    return value


def main() -> None:
    args = sys.argv[1:]
    top = _option(args, "--profile")
    dump = _option(args, "--dump")
    compare = _option(args, "--compare")
    g1 = load_g1()
    tracker = next((p for p in policies(g1) if p.name == "holosoma_wbt"), None)
    refs = [(n, r) for n, r in list(suite(g1)) + cmu_references(g1) + dance_reference(tracker)
            if not args or any(o in n for o in args)]
    policy = make_policy("wbc", g1=g1)
    profiler = cProfile.Profile() if top else None
    results = []
    for name, ref in refs:
        if profiler:
            profiler.enable()
        res = rollout_batch(g1, policy, [ref])[0]
        if profiler:
            profiler.disable()
        print(row(name, res), flush=True)
        results.append((name, res))
    v = [r.verdict for _, r in results]
    cpu = np.array([r.cpu_seconds for _, r in results])
    print(f"\nwbc: {len(v)} rollouts, upright {sum(x.upright for x in v)}, tracked "
          f"{sum(x.tracked for x in v)}, strictly tracked {sum(x.tracked_strict for x in v)}, "
          f"PASS {sum(x.gate == 0 for x in v)}; e mean over upright "
          f"{np.mean([x.tracking_error for x in v if x.upright]):.4f} rad; CPU per rollout "
          f"median {np.median(cpu):.3f} s, p90 {np.percentile(cpu, 90):.3f} s "
          f"(min {cpu.min():.3f}, max {cpu.max():.3f}; goal 0.3 s)")
    if dump:
        np.savez(dump, **{f"{n}|{key}": getattr(r, key) for n, r in results
                          for key in ("achieved_q", "achieved_base_pos", "achieved_base_quat")})
    if compare:
        old = np.load(compare)
        for n, r in results:
            a, b = old[f"{n}|achieved_q"], r.achieved_q
            same = a.shape == b.shape and np.array_equal(a, b)
            k = min(len(a), len(b))
            diff = float(np.abs(a[:k] - b[:k]).max()) if k else 0.0
            print(f"{n[:26]:<26} frames {len(a)} -> {len(b)} "
                  f"{'identical' if same else f'max |dq| {diff:.2e} rad'}")
    if profiler:
        pstats.Stats(profiler).sort_stats("tottime").print_stats(int(top))


if __name__ == "__main__":
    main()
