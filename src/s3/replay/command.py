"""``./s3 replay LOG [--labels FILE] [--out DIR]``: the replay report of a recorded log."""

from __future__ import annotations

import math
from pathlib import Path

from s3.errors import S3Error

USAGE = "usage: ./s3 replay LOG [--labels FILE] [--out DIR]   (LOG: a bag folder or .mcap file)"


def parse_args(args: list[str]) -> tuple[Path, Path | None, Path | None] | str:
    """(log, labels, out) from ``args``, or the error message."""
    log = labels = out = None
    i = 0
    while i < len(args):
        a = args[i]
        if a in ("--labels", "--out"):
            if i + 1 >= len(args):
                return f"{a} needs a value"
            if a == "--labels":
                labels = Path(args[i + 1])
            else:
                out = Path(args[i + 1])
            i += 2
            continue
        if a.startswith("-"):
            return f"unknown option {a!r}"
        if log is not None:
            return f"one LOG only, got {log} and {a}"
        log = Path(a)
        i += 1
    if log is None:
        return "LOG is missing"
    return log, labels, out


def default_out(log: Path) -> Path:
    """``<bag folder>/replay`` for a folder, ``<file stem>_replay`` beside a file."""
    return log / "replay" if log.is_dir() else log.with_name(f"{log.stem}_replay")


def run(args: list[str]) -> int:
    from s3.replay.report import read_labels, replay, write_report

    parsed = parse_args(args)
    if isinstance(parsed, str):
        print(f"./s3 replay: {parsed}\n{USAGE}")
        return 2
    log, labels_path, out = parsed
    if not log.exists():
        print(f"./s3 replay: {log} does not exist\n{USAGE}")
        return 2
    try:
        labels = read_labels(labels_path) if labels_path is not None else None
        result = replay(log, labels)
        report = write_report(result, out or default_out(log))
    except S3Error as exc:
        print(f"./s3 replay: {exc}")
        return 1
    print(f"Replay of {log}: {len(result.clips)} executed clip(s)\n")
    print(f"{'request':<14} {'candidate':<16} {'state':<10} {'frames':>9} {'sim e':>7} "
          f"{'exec e':>7} {'lag s':>6} {'e@lag':>7} {'lost s':>6} {'sim tilt':>9} "
          f"{'exec tilt':>9}  prompt")
    for c in result.clips:
        frames = f"{c.alignment.frames_found}/{c.alignment.num_frames}" if c.alignment else "-"
        lost = f"{'-':>6}" if c.robot == "real" else _num(c.sim_time_lost_s(), 6, 2)
        print(f"{c.request_id:<14} {f'{c.candidate_index} ({c.retargeter})':<16} {c.state:<10} "
              f"{frames:>9} {_num(c.sim_tracking_error)} {_num(c.exec_tracking_error)} "
              f"{_num(c.lag_s, 6, 2)} {_num(c.e_at_lag)} {lost} "
              f"{_deg(c.sim_max_tilt)} {_deg(c.exec_max_tilt)}  {c.prompt}")
        if c.problem:
            print(f"{'':<14} ! {c.problem}")
    print(f"\ne in rad, tilt in deg; lag s: the best-fit lag of the executed joints, e@lag: e "
          "there; lost s: simulated time the sim fell behind the wall clock during the clip")
    print(f"Pearson r (simulated e, executed e): {result.pearson.text()}")
    if result.auroc is not None:
        print(f"AUROC of simulated max tilt for instability: {result.auroc.text()}")
    print(f"report: {report}")
    return 0


def _num(v: float, width: int = 7, digits: int = 3) -> str:
    return f"{v:{width}.{digits}f}" if math.isfinite(v) else f"{'n/a':>{width}}"


def _deg(v: float) -> str:
    return f"{math.degrees(v):9.1f}" if math.isfinite(v) else f"{'n/a':>9}"
