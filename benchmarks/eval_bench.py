"""Wall time per prompt of ``./s3 eval`` at N = 8 with the embedded defaults (procedural
generator, direction and position retargeters, wbc rollouts), on this machine.

    ./s3 bench eval [--prompts K] [--workers W] [--n 8]

Runs the first K captions (default 6, one per category) of benchmarks/eval_captions.txt into
a fresh folder (nothing cached) and prints the wall time per prompt and per rollout.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from s3_eval.captions import CATEGORIES, read_prompts
from s3_eval.run import RunConfig, run

CAPTIONS = Path(__file__).resolve().parent / "eval_captions.txt"


def one_per_category(k: int):
    prompts = read_prompts(CAPTIONS)
    picked, seen = [], set()
    while len(picked) < min(k, len(prompts)):
        for p in prompts:
            if p not in picked and (p.category not in seen or len(seen) == len(CATEGORIES)):
                picked.append(p)
                seen.add(p.category)
                break
        if len(seen) == len(CATEGORIES):
            seen = set()
    return picked


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--prompts", type=int, default=6)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--n", type=int, default=8)
    args = ap.parse_args()
    prompts = one_per_category(args.prompts)
    config = RunConfig(n=args.n)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rows = run(prompts, config, out, workers=args.workers, progress=False)
        wall = time.perf_counter() - t0
    rollouts = len(rows)
    print(f"./s3 eval, embedded defaults (generator {config.generator}, retargeters "
          f"{','.join(config.retargeters)}, policy {config.policy}), N = {config.n}, "
          f"{args.workers} worker(s), {os.cpu_count()} cores on the machine")
    print(f"{'prompts':>8} {'rollouts':>9} {'wall s':>8} {'s/prompt':>9} {'s/rollout':>10}")
    print(f"{len(prompts):>8} {rollouts:>9} {wall:>8.1f} {wall / len(prompts):>9.1f} "
          f"{wall / rollouts:>10.2f}")
    print("categories: " + ", ".join(p.category for p in prompts))
    failed = [r for r in rows if r.error]
    if failed:
        print(f"{len(failed)} rows failed, first: {failed[0].error}")


if __name__ == "__main__":
    main()
