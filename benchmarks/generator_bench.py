"""Benchmark of the procedural generator: latency for N = 8 and vocabulary coverage.

Run: ./s3 bench generator
Prints the median and p90 milliseconds to generate N = 8 candidates for a 10-word prompt, and
how many of the captions in captions.txt map to a primitive other than idle standing, by how
(keyword or text similarity).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from s3.generation import make_backend
from s3.generation.procedural.text_plan import plan_text

PROMPT = "a person walks forward slowly then waves his right hand"  # 10 words


def main() -> None:
    backend = make_backend("procedural")
    backend.generate(PROMPT, 0)  # warm up imports and caches
    times = []
    for rep in range(30):
        t0 = time.perf_counter()
        backend.generate_batch(PROMPT, range(rep * 8, rep * 8 + 8))
        times.append((time.perf_counter() - t0) * 1000.0)
    times.sort()
    print(f"N = 8 on a {len(PROMPT.split())}-word prompt: median {statistics.median(times):.1f} ms, "
          f"p90 {times[int(0.9 * len(times))]:.1f} ms over {len(times)} runs")

    captions = [c.strip() for c in (Path(__file__).parent / "captions.txt").read_text().splitlines()
                if c.strip()]
    keyword = similar = idle_only = 0
    examples = []
    for caption in captions:
        actions = plan_text(caption).actions()
        moving = [a for a in actions if a.primitive != "idle"]
        if not moving:
            idle_only += 1
            examples.append(f"  idle: {caption!r}")
        elif all(a.matched_by == "keyword" for a in moving):
            keyword += 1
        else:
            similar += 1
            examples.append(f"  similar: {caption!r} -> {[a.primitive for a in moving]}")
        backend.generate(caption, 0)
    total = len(captions)
    print(f"{total} captions: {keyword + similar} map to a primitive other than idle "
          f"({keyword} by keyword, {similar} by text similarity), {idle_only} to idle only")
    print("\n".join(examples))


if __name__ == "__main__":
    main()
