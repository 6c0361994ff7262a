"""The replay report on the operator console's page: the session's executed clips, simulated
against executed tracking error, read from the recorder's current log (``s3.replay``) as soon
as a clip has run.

The recorder flushes its MCAP file every second and a sequential read takes every complete
chunk of a file still being written, so a clip that just ended is in the log a moment later:
:class:`ReplayWatch` re-reads the log until each clip the console saw end is in the report
(at most ``attempts`` reads per clip), then waits for the next one.
"""

from __future__ import annotations

import time
from pathlib import Path

from s3.errors import S3Error

ATTEMPTS = 6
"""Reads of the log per ended execution before its clip is given up (not in the log)."""


def replay_summary(log: Path, clock=time.time) -> dict:
    """The page's replay report of ``log`` (a bag folder or .mcap file): ``columns`` and
    ``rows`` (the replay report's per-clip table, ``s3.replay.report``), ``pearson``,
    ``problems``, ``request_ids``; ``error`` (with no rows) when the log cannot be replayed."""
    from s3.replay.report import CLIP_COLUMNS, clip_cells, replay
    base = {"log": str(log), "columns": list(CLIP_COLUMNS), "rows": [], "request_ids": [],
            "problems": [], "pearson": "", "error": "", "made_at": clock()}
    if not Path(log).exists():
        return {**base, "error": f"the recording {log} is not on this host (the console "
                                 f"replays it only where the recorder writes it)"}
    try:
        result = replay(Path(log))
    except S3Error as exc:
        return {**base, "error": str(exc)}
    return {**base, "rows": [clip_cells(c) for c in result.clips],
            "request_ids": [c.request_id for c in result.clips],
            "problems": [f"{c.request_id}: {c.problem}" for c in result.clips if c.problem],
            "pearson": f"Pearson r (simulated e, executed e): {result.pearson.text()}"}


class ReplayWatch:
    """Which ended executions the page's report still lacks, and when to read the log again.

    Not thread-safe by itself: the console calls it from its ROS thread only."""

    def __init__(self, attempts: int = ATTEMPTS) -> None:
        self.attempts = attempts
        self.pending: dict[str, int] = {}  # request id -> reads left
        self.summary: dict | None = None

    def ended(self, request_id: str) -> None:
        """An execution request ended: its clip (if it ran) should appear in the report."""
        self.pending[request_id] = self.attempts

    @property
    def due(self) -> bool:
        return bool(self.pending)

    def update(self, summary: dict) -> None:
        """Take a fresh report; the clips it holds, and those read too often, are done."""
        self.summary = summary
        found = set(summary.get("request_ids", []))
        for rid in list(self.pending):
            self.pending[rid] -= 1
            if rid in found or self.pending[rid] <= 0 or summary.get("error"):
                del self.pending[rid]
