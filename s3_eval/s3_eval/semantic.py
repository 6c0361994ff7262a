"""The semantic side of the report: per-sample distances for the semantic arm, and the
HumanML3D evaluator's scores of the executed choice at the three stages.

The semantic arm's distance (lower = better match), preferred first:

1. ``matching``: the text-motion evaluator's matching distance between the caption and the
   executed clip (the rollout projected back to the 22 joints), through
   ``s3.semantic_scores.semantic_scores``;
2. ``fidelity`` (the documented fallback when the evaluator's files are absent): the executed
   clip's distance to the generated motion (:func:`s3_eval.fidelity.executed_distance`, m).

Both need the run's per-sample cache and the G1 -> 22-joint projection (``s3.g1_joints22``);
without them the arm is skipped and ``skipped`` says why.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from s3 import humanml3d as hm
from s3_eval.arms import PromptChoice, SampleKey, sample_key
from s3_eval.executed import g1_clip_joints, projection_available
from s3_eval.fidelity import executed_distance
from s3_eval.table import CachedSample, SampleRow, load_all

MIN_CLIP_FRAMES = 5
"""Frames (20 fps) an executed clip needs to be scored: the evaluator reads motions in units of
4 feature rows, one joint frame more (``s3.t2m_evaluator.UNIT_LENGTH`` + 1)."""


@dataclass(frozen=True)
class SemanticDistances:
    """distances: per sample key, lower = better match (missing or NaN: no value); kind
    'matching' (the evaluator's) or 'fidelity' (the fallback), '' when skipped."""

    distances: dict[SampleKey, float] = field(default_factory=dict)
    kind: str = ""
    unit: str = ""
    skipped: str = ""
    evaluator_skipped: str = ""

    @property
    def available(self) -> bool:
        return not self.skipped

    @property
    def description(self) -> str:
        if self.skipped:
            return f"skipped ({self.skipped})"
        if self.kind == "matching":
            return ("the HumanML3D evaluator's matching distance between the caption and the "
                    "executed clip projected to the 22 joints (lower = better)")
        return ("fallback, the text-motion evaluator did not run "
                f"({self.evaluator_skipped or 'no reason given'}): the executed clip's mean "
                "per-joint position error against the generated motion after aligning the "
                "root and the skeleton's size, m (lower = closer to what was generated)")


def skipped(reason: str) -> SemanticDistances:
    return SemanticDistances(skipped=reason)


def load_cache(cache_dir: Path | None) -> tuple[dict[SampleKey, CachedSample], str]:
    """The cached samples by key, and '' or why there are none."""
    if cache_dir is None:
        return {}, "no per-sample cache was given, so there are no motions to score"
    if not Path(cache_dir).is_dir():
        return {}, f"the per-sample cache {cache_dir} does not exist"
    samples = {sample_key(s.row): s for s in load_all(cache_dir)}
    return samples, "" if samples else f"the per-sample cache {cache_dir} is empty"


def load_g1():
    """The default G1 model (the projection's forward kinematics)."""
    from s3.g1_model import load_g1
    return load_g1()


def executed_clips(rows: Sequence[SampleRow], samples: Mapping[SampleKey, CachedSample], g1
                   ) -> dict[SampleKey, np.ndarray]:
    """The executed clip (T, 22, 3) m 20 fps of every row that ran and is cached, with at
    least ``MIN_CLIP_FRAMES`` frames."""
    clips = {}
    for row in rows:
        sample = samples.get(sample_key(row))
        if row.error or sample is None:
            continue
        joints = g1_clip_joints(g1, sample, "rollout")
        if joints is not None and joints.shape[0] >= MIN_CLIP_FRAMES:
            clips[sample_key(row)] = joints
    return clips


def evaluator_distances(rows: Sequence[SampleRow], clips: Mapping[SampleKey, np.ndarray],
                        files: Path | None) -> tuple[dict[SampleKey, float], str]:
    """The evaluator's matching distance of each clip to its row's caption, and '' or why the
    evaluator did not run."""
    try:
        from s3.semantic_scores import semantic_scores
    except ImportError as exc:
        return {}, f"s3.semantic_scores cannot be imported ({exc})"
    captions = {sample_key(r): r.caption for r in rows}
    keys = list(clips)
    scores = semantic_scores([captions[k] for k in keys], {"executed": [clips[k] for k in keys]},
                             files)
    stage = scores.stages.get("executed")
    if scores.skipped or stage is None or stage.skipped:
        return {}, scores.skipped or (stage.skipped if stage else "no executed stage")
    return dict(zip(keys, stage.matching_distance)), ""


def semantic_distances(rows: Sequence[SampleRow], samples: Mapping[SampleKey, CachedSample],
                       why_no_samples: str = "", files: Path | None = None,
                       g1=None) -> SemanticDistances:
    """The semantic arm's distances of ``rows`` from their cached ``samples``: the
    evaluator's (files ``files``, default ``$S3_T2M_EVALUATOR``) or else the fallback."""
    if not samples:
        return skipped(why_no_samples or "no cached samples")
    missing = projection_available()
    if missing:
        return skipped(missing)
    clips = executed_clips(rows, samples, g1 if g1 is not None else load_g1())
    if not clips:
        return skipped(f"no cached rollout has a clip of {MIN_CLIP_FRAMES} frames or more")
    distances, why = evaluator_distances(rows, clips, files)
    if distances:
        return SemanticDistances(distances, kind="matching", unit="evaluator distance")
    fidelity = {k: executed_distance(samples[k].joints_generated, hm.FPS, j, hm.FPS)
                for k, j in clips.items()}
    return SemanticDistances(fidelity, kind="fidelity", unit="m", evaluator_skipped=why)


def _clip_of(sample: CachedSample | None, which: str, g1) -> np.ndarray | None:
    if sample is None:
        return None
    if which == "generated":
        joints = np.asarray(sample.joints_generated)
    else:
        joints = g1_clip_joints(g1, sample, which)
    return joints if joints is not None and joints.shape[0] >= MIN_CLIP_FRAMES else None


def stage_scores_markdown(choices: Sequence[PromptChoice],
                          samples: Mapping[SampleKey, CachedSample], why_no_samples: str = "",
                          files: Path | None = None, g1=None) -> str:
    """The evaluator's R-precision and matching score over one clip per prompt: the physics
    choice at the three stages (generated, reference, executed), and the executed clip of the
    single sample and of the semantic arm when computed; or the line saying why not."""
    if not samples:
        return f"Semantic scores: skipped ({why_no_samples or 'no cached samples'})\n"
    missing = projection_available()
    if missing:
        return f"Semantic scores: skipped ({missing})\n"
    try:
        from s3.semantic_scores import semantic_scores
    except ImportError as exc:
        return f"Semantic scores: skipped (s3.semantic_scores cannot be imported: {exc})\n"
    g1 = g1 if g1 is not None else load_g1()

    def sample_of(c: PromptChoice, arm: str) -> CachedSample | None:
        o = c.chosen.get(arm)
        return None if o is None else samples.get(
            (c.prompt.source, c.prompt.prompt_id, o.candidate_index, o.retargeter))

    stages = {"generated": ("physics", "generated"), "reference": ("physics", "reference"),
              "executed": ("physics", "rollout"), "executed, single sample": ("single", "rollout")}
    if any("semantic" in c.chosen for c in choices):
        stages["executed, semantic arm"] = ("semantic", "rollout")
    motions = {name: [_clip_of(sample_of(c, arm), which, g1) for c in choices]
               for name, (arm, which) in stages.items()}
    return semantic_scores([c.prompt.caption for c in choices], motions, files).markdown()
