"""Benchmark of the MoMask backend on CPU with full-size random weights.

Run: ./s3 bench momask   (writes ~500 MB of random checkpoints and CLIP to .cache/bench_momask)
Prints seconds to sample N = 8 candidates of one prompt as one batch versus one at a time (8
batches of 1), the time of each stage (CLIP, length estimator, masked transformer, residual
transformer, VQ decoding, recover_from_ric, foot-IK refit), and the peak resident memory.

The weights are random, so lengths are fixed (``FRAMES``) to make runs comparable; with the
released weights the estimated lengths vary per prompt and the cost scales with them.
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from s3.humanml3d_features import recover_from_ric
from s3.momask.foot_ik import refit_many_to_template
from s3.momask.pipeline import MomaskPipeline, SamplingSettings
from s3.momask.random_checkpoints import write_checkpoint_tree, write_clip

PROMPT = "a person walks forward and waves with the right hand"
N = 8
FRAMES = 120          # 6 s at 20 fps, 30 tokens
REPEATS = 3
CACHE = Path(__file__).resolve().parents[1] / ".cache" / "bench_momask"


def _files() -> tuple[Path, Path]:
    """The random files, written by a child process so this one's peak memory is inference's."""
    ckpt, clip = CACHE / "checkpoints", CACHE / "ViT-B-32.pt"
    if not (ckpt / "t2m" / "length_estimator" / "model" / "finest.tar").is_file() or \
            not clip.is_file():
        subprocess.run([sys.executable, __file__, "--write-files"], check=True)
    return ckpt, clip


def _write_files() -> None:
    write_checkpoint_tree(CACHE / "checkpoints")
    write_clip(CACHE / "ViT-B-32.pt", size="vit-b-32")


def _rss_mib() -> float:
    """MiB, peak resident memory of this process so far."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _current_rss_mib() -> float:
    """MiB, resident memory now."""
    return int(Path("/proc/self/statm").read_text().split()[1]) * resource.getpagesize() / 2**20


def _stages(pipe: MomaskPipeline, n: int, settings: SamplingSettings) -> dict[str, float]:
    """Seconds per stage for one batch of n (the same calls MomaskPipeline.sample makes)."""
    texts = [PROMPT] * n
    lens = torch.full((n,), FRAMES // 4, dtype=torch.long)
    t: dict[str, float] = {}
    with torch.no_grad():
        t0 = time.perf_counter(); cond = pipe.clip(texts); t["clip"] = time.perf_counter() - t0
        t0 = time.perf_counter(); pipe.length.sample(cond); t["length"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        base = pipe.mask.generate(cond, lens, settings.time_steps, settings.cond_scale,
                                  settings.temperature, settings.topk_filter_thres)
        t["masked transformer"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ids = pipe.res.generate(base, cond, lens, 1.0, settings.res_topk_filter_thres,
                                settings.res_cond_scale)
        t["residual transformer"] = time.perf_counter() - t0
        t0 = time.perf_counter(); out = pipe.vq.decode(ids).numpy(); t["vq decode"] = time.perf_counter() - t0
    data = out * pipe.std + pipe.mean
    t0 = time.perf_counter()
    joints = [recover_from_ric(d.astype(np.float32)) for d in data]
    t["recover_from_ric"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    refit_many_to_template(joints, settings.ik_iterations, settings.foot_ik)
    t["foot-IK refit"] = time.perf_counter() - t0
    return t


def main() -> None:
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU")
    t0 = time.perf_counter()
    ckpt, clip = _files()
    print(f"random full-size files ready in {time.perf_counter() - t0:.1f} s ({CACHE})")
    base_rss = _rss_mib()   # python, torch and numpy imported
    t0 = time.perf_counter()
    pipe = MomaskPipeline.from_files(ckpt, clip)
    print(f"load: {time.perf_counter() - t0:.1f} s, peak RSS {_rss_mib():.0f} MiB, resident "
          f"after load {_current_rss_mib():.0f} MiB (after imports, before load: "
          f"{base_rss:.0f} MiB)")
    settings = SamplingSettings()
    pipe.sample([PROMPT], seed=0, num_frames=[FRAMES])     # warm up

    batched, single = [], []
    for rep in range(REPEATS):
        t0 = time.perf_counter()
        pipe.sample([PROMPT] * N, seed=rep, num_frames=[FRAMES] * N)
        batched.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for k in range(N):
            pipe.sample([PROMPT], seed=rep * N + k, num_frames=[FRAMES])
        single.append(time.perf_counter() - t0)
    print(f"N = {N}, {FRAMES} frames each ({FRAMES / 20:.0f} s): one batch "
          f"{statistics.median(batched):.2f} s, one at a time {statistics.median(single):.2f} s "
          f"(median of {REPEATS}; x{statistics.median(single) / statistics.median(batched):.2f})")

    for n in (N, 1):
        stages = _stages(pipe, n, settings)
        total = sum(stages.values())
        parts = ", ".join(f"{k} {v:.2f} s ({100 * v / total:.0f}%)" for k, v in stages.items())
        print(f"stages, batch of {n}: {parts}")
    print(f"peak RSS {_rss_mib():.0f} MiB, resident now {_current_rss_mib():.0f} MiB")


if __name__ == "__main__":
    if sys.argv[1:] == ["--write-files"]:
        _write_files()
    else:
        main()
