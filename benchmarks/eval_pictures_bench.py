"""Pictures of an `./s3 eval` run's rollouts, from its per-sample cache: prompts whose single
sample fell and the clip S3's physics selection executed instead, each reference row above the
rollout it judged, at 7 instants of the timeline.

    ./s3 bench eval_pictures OUT_DIR [COUNT]     # writes OUT_DIR/picture_<category>_<prompt>.png
"""
import sys
from pathlib import Path

import numpy as np
from s3.g1_model import load_g1
from s3.render import render_pose_rows
from s3_eval.arms import UNION, choose, fitted_normalizer, group_prompts, retargeter_order
from s3_eval.table import read_csv, key_of, load_cached

out = Path(sys.argv[1])
count = int(sys.argv[2]) if len(sys.argv) > 2 else 3
rows = read_csv(out / "samples.csv")
g1 = load_g1()
norm = fitted_normalizer(rows)
R = retargeter_order(rows)
done = 0
for p in group_prompts(rows):
    if p.category not in ("ballistic", "locomotion", "squat/bend"):
        continue
    c = choose(p, UNION, R, norm)
    single, phys = c.chosen["single"], c.chosen["physics"]
    if single is None or phys is None or single.upright or not phys.upright:
        continue
    tiles = []
    for o, what in ((single, "single sample"), (phys, "S3 choice")):
        row = next(r for r in p.rows if (r.sample, r.retargeter) == o.key)
        s = load_cached(out / "cache", key_of(row))
        ref, sim = s.qpos_reference, s.qpos_rollout
        idx = np.linspace(0, len(ref) - 1, 7).round().astype(int)
        simidx = np.minimum(idx, len(sim) - 1)
        tag = f"{what}: s{row.sample} {row.retargeter} {row.gate}"
        tiles.append((f"reference ({tag})", ref[idx, 7:], ref[idx, :3], ref[idx, 3:7]))
        tiles.append((f"rollout ({'upright' if row.upright else 'FELL'})", sim[simidx, 7:],
                      sim[simidx, :3], sim[simidx, 3:7]))
    path = out / f"picture_{p.category.replace('/', '_')}_{p.prompt_id}.png"
    render_pose_rows(g1, tiles, path, size=(200, 250))
    print(path, "|", p.caption, "| single", single.key, "physics", phys.key)
    done += 1
    if done >= count:
        break
