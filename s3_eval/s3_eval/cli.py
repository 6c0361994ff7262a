"""``./s3 eval PROMPTS [options]``: run the evaluation, write ``<out>/samples.csv`` and the report.

``src/s3/cli.py`` runs this module in a subprocess (``python -m s3_eval``): the core does not
import the tool package (tests/test_layering.py).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

from s3.errors import S3Error

from s3_eval.captions import parse_counts, read_prompts, stratified_sample
from s3_eval.run import DEFAULT_POLICY, DEFAULT_RETARGETERS, RunConfig, check_config, run
from s3_eval.table import write_csv

MOMASK_ENV = ("S3_MOMASK_CHECKPOINTS", "S3_MOMASK_CLIP")
"""Environment variables that make the generator MoMask, as for ./s3 demo (both must be set)."""
DEFAULT_OUT = "out/eval"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="./s3 eval", description="Every prompt x N samples x retargeters through generation, "
        "retargeting and rollout (cached per sample: a rerun resumes), then the report.")
    p.add_argument("prompts", help="a caption file (one a line, optionally MOTION<TAB>caption), "
                   "or HumanML3D's folder (with texts/) or its texts/ folder")
    p.add_argument("--split", default="", help="HumanML3D split file (default: test.txt beside "
                   "texts/)")
    p.add_argument("--n", type=int, default=8, help="samples per prompt (default 8)")
    p.add_argument("--retargeters", default=",".join(DEFAULT_RETARGETERS),
                   help="comma-separated (default direction,position)")
    p.add_argument("--policy", default=DEFAULT_POLICY,
                   help=f"tracking policy of the rollouts (default {DEFAULT_POLICY}, the "
                   "verifier's)")
    p.add_argument("--sonic-model-dir", default="", help="folder of the SONIC models "
                   "(--policy sonic)")
    p.add_argument("--generator", default="", help="generator backend (default: momask when "
                   f"{' and '.join(MOMASK_ENV)} are set, else procedural)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--workers", type=int, default=0,
                   help="worker processes (default: the cores this process may use)")
    p.add_argument("--motions", default="", help="folder of the prompts' real motions (.npy "
                   "HumanML3D joints or .bvh), sent through the same path as the control")
    p.add_argument("--graph", action="store_true",
                   help="roll out on the verifier pool of the running graph (./s3 up)")
    p.add_argument("--sample-counts", default="", help="draw this many prompts per category, "
                   "e.g. locomotion=40,turning=40 (seeded by --seed)")
    p.add_argument("--seed", type=int, default=0, help="base seed: sample i has seed + i; "
                   "also seeds the --sample-counts draw (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def config_of(args: argparse.Namespace) -> RunConfig:
    generator, options = args.generator, {}
    momask = [os.environ.get(n, "").strip() for n in MOMASK_ENV]
    if not generator:
        generator = "momask" if all(momask) else "procedural"
    if generator == "momask":
        if not all(momask):
            raise S3Error(f"--generator momask needs {' and '.join(MOMASK_ENV)} (the MoMask "
                          "checkpoints folder and the CLIP weights)")
        options = {"checkpoints": momask[0], "clip": momask[1]}
    retargeters = tuple(r.strip() for r in args.retargeters.split(",") if r.strip())
    return RunConfig(n=args.n, retargeters=retargeters, policy=args.policy, generator=generator,
                     generator_options=options, motions=args.motions, base_seed=args.seed,
                     sonic_model_dir=args.sonic_model_dir, graph=args.graph)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def write_report(rows, out_dir: Path) -> str:
    """The report of ``s3_eval.report`` if that module exists; what was written, in words."""
    try:
        report = importlib.import_module("s3_eval.report")
    except ModuleNotFoundError as exc:
        if exc.name != "s3_eval.report":
            raise
        return f"no report module yet (s3_eval.report); the table is {out_dir / 'samples.csv'}"
    written = report.write_report(rows, out_dir, out_dir / "cache")
    return f"report: {written}" if written else f"report written to {out_dir}"


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        config = config_of(args)
        check_config(config)
        prompts = read_prompts(args.prompts, args.split or None)
        if args.sample_counts:
            prompts = stratified_sample(prompts, parse_counts(args.sample_counts), seed=args.seed)
        workers = args.workers or default_workers()
        out = Path(args.out)
        print(f"./s3 eval: {len(prompts)} prompts x {config.n} samples x "
              f"{len(config.retargeters)} retargeters ({', '.join(config.retargeters)}), "
              f"generator {config.generator}, policy {config.policy}, "
              f"{'the graph verifier pool' if config.graph else f'{workers} workers'}, "
              f"out {out}", flush=True)
        rows = run(prompts, config, out, workers=workers, progress=not args.no_progress)
        table = write_csv(rows, out / "samples.csv")
        failed = sum(1 for r in rows if r.error)
        print(f"./s3 eval: {len(rows)} rows ({failed} failed) in {table}", flush=True)
        try:
            print(f"./s3 eval: {write_report(rows, out)}", flush=True)
        except Exception as exc:  # noqa: BLE001 - the table is written; say so beside the failure
            import traceback
            traceback.print_exc()
            print(f"./s3 eval: the report failed ({exc!r}); the per-sample table is {table} "
                  "(rerun: cached samples are not recomputed)", file=sys.stderr)
            return 1
    except S3Error as exc:
        print(f"./s3 eval: {exc}", file=sys.stderr)
        return 1
    return 0
