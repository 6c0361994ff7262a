"""The replay report: per executed clip the verifier's simulated tracking error and max tilt
beside the executed ones, Pearson r between simulated and executed e, with labels the AUROC of
simulated max tilt for instability, PNG plots and a Markdown file."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from s3 import stats
from s3.errors import S3Error
from s3.replay.executions import ExecutedClip, read_executions
from s3.replay.lag import frame_error_at

MIN_CLIPS_FOR_R = 3
"""Pearson r of fewer pairs says nothing (2 points always lie on a line): reported n/a."""
TRUE_WORDS = {"true", "yes", "1", "unstable"}
FALSE_WORDS = {"false", "no", "0", "stable"}


class LabelsError(S3Error):
    """A labels file cannot be read as request_id -> unstable true/false."""


@dataclass
class Statistic:
    """A figure over the clips, or why there is none (``value`` NaN, ``why`` says)."""

    value: float
    n: int
    why: str = ""

    def text(self, digits: int = 3) -> str:
        if math.isnan(self.value):
            return f"n/a (n = {self.n}: {self.why})"
        return f"{self.value:.{digits}f} (n = {self.n})"


@dataclass
class Replay:
    log: Path
    clips: list[ExecutedClip]
    pearson: Statistic
    auroc: Statistic | None  # None: no labels given
    labels: dict[str, bool] | None


def _boolean(value: object, where: str) -> bool:
    if isinstance(value, bool):
        return value
    word = str(value).strip().lower()
    if word in TRUE_WORDS:
        return True
    if word in FALSE_WORDS:
        return False
    raise LabelsError(f"{where}: {value!r} is not true/false")


def read_labels(path: Path) -> dict[str, bool]:
    """request_id -> unstable from a CSV (columns request_id, unstable; a header row starting
    ``request_id`` optional)
    or a YAML mapping (``request_id: true``)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LabelsError(f"cannot read the labels file {path}: {exc.strerror}") from None
    labels: dict[str, bool] = {}
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as exc:
            raise LabelsError(f"{path}: not YAML: {exc}") from None
        if not isinstance(data, dict):
            raise LabelsError(f"{path}: expected a mapping request_id: true/false")
        for key, value in data.items():
            labels[str(key)] = _boolean(value, f"{path}: {key}")
        return labels
    for i, row in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in row]
        if not cells or not any(cells) or cells[0].startswith("#"):
            continue
        if len(cells) < 2:
            raise LabelsError(f"{path} line {i}: expected request_id,unstable")
        if not labels and cells[0].lower() in ("request_id", "request", "id"):
            continue  # a header row
        labels[cells[0]] = _boolean(cells[1], f"{path} line {i}")
    return labels


def _pearson(clips: list[ExecutedClip]) -> Statistic:
    pairs = [(c.sim_tracking_error, c.exec_tracking_error) for c in clips
             if math.isfinite(c.sim_tracking_error) and math.isfinite(c.exec_tracking_error)]
    n = len(pairs)
    if n < MIN_CLIPS_FOR_R:
        return Statistic(math.nan, n, f"needs at least {MIN_CLIPS_FOR_R} clips measured in both")
    try:
        return Statistic(stats.pearson_r(*zip(*pairs)), n)
    except ValueError as exc:
        return Statistic(math.nan, n, str(exc))


def _auroc(clips: list[ExecutedClip], labels: dict[str, bool]) -> Statistic:
    pairs = [(labels[c.request_id], c.sim_max_tilt) for c in clips
             if c.request_id in labels and math.isfinite(c.sim_max_tilt)]
    try:
        return Statistic(stats.auroc(*zip(*pairs)) if pairs else math.nan, len(pairs),
                         "" if pairs else "no labelled clip has a simulated max tilt")
    except ValueError as exc:
        return Statistic(math.nan, len(pairs), str(exc))


def replay(log: Path, labels: dict[str, bool] | None = None) -> Replay:
    clips = read_executions(Path(log))
    return Replay(log=Path(log), clips=clips, pearson=_pearson(clips),
                  auroc=None if labels is None else _auroc(clips, labels), labels=labels)


def _fmt(value: float, digits: int = 3) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.{digits}f}"


CLIP_COLUMNS = ("request", "prompt", "candidate", "state", "frames", "sim e (rad)",
                "executed e (rad)", "best lag (s)", "e at best lag (rad)", "sim time lost (s)",
                "sim max tilt (deg)", "executed max tilt (deg)")
"""The per-clip table's columns (the Markdown report's and the operator console's). Best lag:
how late the executed joints ran behind their frames where e is least (``s3.replay.lag``);
sim time lost: wall time the simulated G1's clock did not advance during the clip (its slips
under load; "-" for a real robot, whose LowState.tick unit is undocumented)."""


def clip_cells(c: ExecutedClip) -> list[str]:
    """One clip's row of the per-clip table, in ``CLIP_COLUMNS`` order."""
    frames = f"{c.alignment.frames_found}/{c.alignment.num_frames}" if c.alignment else "-"
    lost = "-" if c.robot == "real" else _fmt(c.sim_time_lost_s(), 2)
    return [c.request_id, c.prompt, f"{c.candidate_index} ({c.retargeter})", c.state, frames,
            _fmt(c.sim_tracking_error), _fmt(c.exec_tracking_error), _fmt(c.lag_s, 2),
            _fmt(c.e_at_lag), lost,
            _fmt(math.degrees(c.sim_max_tilt), 1), _fmt(math.degrees(c.exec_max_tilt), 1)]


def clip_table(result: Replay) -> list[str]:
    """The per-clip table as Markdown rows."""
    rows = ["| " + " | ".join(CLIP_COLUMNS) + " |", "|" + "---|" * len(CLIP_COLUMNS)]
    for c in result.clips:
        rows.append("| " + " | ".join(cell.replace("|", "/") for cell in clip_cells(c)) + " |")
    return rows


def plot_sim_vs_executed(result: Replay, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    pts = [(c.sim_tracking_error, c.exec_tracking_error, c) for c in result.clips
           if math.isfinite(c.sim_tracking_error) and math.isfinite(c.exec_tracking_error)]
    top = max([max(s, e) for s, e, _ in pts], default=0.1) * 1.15
    ax.plot([0, top], [0, top], "k--", lw=1, label="identity")
    for s, e, c in pts:
        done = c.state == "DONE"
        ax.plot(s, e, "o" if done else "x", color="tab:blue" if done else "tab:red")
        ax.annotate(c.request_id if done else f"{c.request_id} ({c.state})", (s, e),
                    textcoords="offset points", xytext=(4, 4), fontsize=8)
    r = result.pearson
    r_text = "n/a" if math.isnan(r.value) else f"{r.value:.3f}"
    ax.set(xlim=(0, top), ylim=(0, top), xlabel="simulated e (verifier) [rad]",
           ylabel="executed e (recorded LowState) [rad]",
           title=f"tracking error per clip; Pearson r {r_text} (n = {r.n})")
    ax.title.set_fontsize(10)
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_frame_errors(result: Replay, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measured = [c for c in result.clips if c.executed is not None]
    fig, axes = plt.subplots(max(len(measured), 1), 1, figsize=(8, 2.4 * max(len(measured), 1)),
                             squeeze=False)
    for ax, c in zip(axes[:, 0], measured):
        t, err = c.times_s, c.executed.frame_error
        ax.plot(t, err, lw=1, color="tab:blue", label="executed, mean over joints")
        clip = c.phase[c.frames] == 1
        if clip.any():
            ax.axvspan(t[clip][0], t[clip][-1], color="0.92", zorder=0, label="clip (e frames)")
        if math.isfinite(c.sim_tracking_error):
            ax.axhline(c.sim_tracking_error, color="tab:orange", ls="--", lw=1,
                       label=f"simulated e {c.sim_tracking_error:.3f}")
        ax.axhline(c.exec_tracking_error, color="tab:blue", ls=":", lw=1,
                   label=f"executed e {c.exec_tracking_error:.3f}")
        if c.lag is not None and c.lag.ticks != 0 and c.reference is not None:
            shifted = frame_error_at(c.executed_q, c.reference.joint_pos, c.frames, c.lag.ticks)
            ax.plot(t, shifted, lw=1, color="tab:green", alpha=0.8,
                    label=f"executed at best lag {c.lag_s:.2f} s (e {c.e_at_lag:.3f})")
        ax.set_title(f"{c.request_id}: {c.prompt}", fontsize=9)
        ax.set_ylabel("|q - q_ref| [rad]")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time from the clip's first policy tick [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _clock_note(c: ExecutedClip) -> str:
    """Over the clip's frames: the robot's time lost against the wall and the frames' against
    the robot's clock, then the best lag."""
    lag = "n/a" if c.lag is None else (
        f"best lag {c.lag.ticks} tick(s) ({c.lag_s:.2f} s): e {c.lag.error:.3f} rad there, "
        f"{c.lag.error_at_zero:.3f} at zero lag")
    if c.robot == "real":
        return lag
    return (f"over the clip the robot's clock lost {_fmt(c.sim_time_lost_s(), 3)} s to the "
            f"wall clock and the frames ran {_fmt(c.frames_ahead_s(), 3)} s ahead of the "
            f"robot's clock (negative: behind, ticks the bridge ran late or the log lost; "
            f"positive: more ticks counted than the robot's time holds), {lag}")


def write_report(result: Replay, out: Path) -> Path:
    """Write ``sim_vs_executed.png``, ``joint_error.png`` and ``replay.md`` into ``out``;
    returns the Markdown file."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scatter = plot_sim_vs_executed(result, out / "sim_vs_executed.png")
    over_time = plot_frame_errors(result, out / "joint_error.png")
    lines = [f"# Replay of {result.log}", "",
             f"{len(result.clips)} executed clip(s). Simulated: the verifier's rollout of the "
             "chosen candidate (the selection's outcomes table). Executed: the recorded LowState "
             "against the streamed clip with its stance blends, aligned per policy tick "
             "(s3.replay.align) and measured as s3.criteria does: e = mean |q - q_ref| over the "
             "29 joints and the clip frames, max tilt over every frame. Best lag: the shift "
             "of the reference (policy ticks, shown in s) that minimises executed e, and e at "
             "it: a robot that tracks well but late has a small e at its lag. Sim time lost: "
             "wall time the simulated G1's clock (LowState.tick) did not advance during the "
             "clip, its physics having fallen behind real time on a loaded host.", "",
             *clip_table(result), "",
             f"- Pearson r (simulated e, executed e): {result.pearson.text()}"]
    if result.auroc is not None:
        lines.append(f"- AUROC of simulated max tilt for instability "
                     f"({sum(result.labels.values())} labelled unstable): {result.auroc.text()}")
    notes = []
    for c in result.clips:
        a = c.alignment
        if a is not None and a.frames_found > 1:
            dt = a.tick_intervals_ms()
            notes.append(f"- {c.request_id}: {a.rule}, {a.frames_found}/{a.num_frames} frames, "
                         f"tick interval median {np.median(dt):.1f} ms, max {dt.max():.1f} ms, "
                         f"robot clock per frame median {c.robot_ms_per_frame():.1f} ms "
                         f"(verified at {1e3 / c.fps:.0f}), "
                         f"{c.stale_frames} frame(s) without a LowState in the last 50 ms, "
                         f"{_clock_note(c)}"
                         + (f"; {c.message}" if c.state != "DONE" and c.message else ""))
        if c.problem:
            notes.append(f"- {c.request_id}: {c.problem}")
    lines += ["", "## Alignment", "", *notes, "",
              f"![simulated vs executed e]({scatter.name})", "",
              f"![joint error over time]({over_time.name})", ""]
    path = out / "replay.md"
    path.write_text("\n".join(lines))
    return path
