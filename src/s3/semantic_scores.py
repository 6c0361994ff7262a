"""Semantic fidelity of a prompt set at the three stages of S3: R-precision and matching score.

``semantic_scores`` runs the HumanML3D text-motion evaluator (``s3.t2m_evaluator``) on the
captions against the motions of each stage:

* ``generated``: the generator's joints;
* ``reference``: the retargeted G1 reference, projected back to the 22 joints
  (``s3.g1_joints22.qpos_to_joints22``);
* ``executed``: the simulated rollout, projected the same way.

All enter as (T, 22, 3) m Z-up 20 fps joints (``s3.humanml3d``'s contract) and go through the
same feature conversion, on HumanML3D's skeleton. When the evaluator's files are absent every
stage is skipped with the reason (``SemanticScores.skipped``).

Captions that are HumanML3D ``texts/`` lines (``caption#tokens...``) use their stored spaCy
tokens; free captions use S3's fallback tagger (``s3.t2m_text``), so their scores are close to,
not exactly, the official evaluator's: ``SemanticScores.tagger`` says which was used.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from s3.t2m_evaluator import (CaptionInput, EvaluatorUnavailable, T2MEvaluator, caption_tokens,
                              load_evaluator)
from s3.t2m_metrics import BATCH_SIZE, TOP_K, matching_distances, r_precision

STAGES: tuple[str, ...] = ("generated", "reference", "executed")

TAGGER_STORED = "stored HumanML3D spaCy tokens"
TAGGER_FALLBACK = "S3 fallback tagger (s3.t2m_text; spaCy is not installed)"


@dataclass(frozen=True)
class StageScores:
    """The evaluator's figures for one stage.

    Attributes:
        stage: one of ``STAGES`` (or the caller's own name).
        num_samples: caption-motion pairs scored.
        r_precision: (top 1, top 2, top 3) over full batches of 32; None with fewer than 32.
        matching_score: mean caption-motion distance over all pairs (lower is better).
        matching_distance: per pair, in input order.
        skipped: why nothing was computed ("" when it was).
    """

    stage: str
    num_samples: int = 0
    r_precision: tuple[float, ...] | None = None
    matching_score: float | None = None
    matching_distance: tuple[float, ...] = ()
    skipped: str = ""


@dataclass(frozen=True)
class SemanticScores:
    """Per-stage scores, or the reason the evaluator did not run (``skipped``)."""

    stages: dict[str, StageScores] = field(default_factory=dict)
    skipped: str = ""
    tagger: str = ""
    source: str = ""

    def markdown(self) -> str:
        """A Markdown table of the stages (or the skip reason) for the report."""
        if self.skipped:
            return f"Semantic scores: {self.skipped}\n"
        lines = ["| stage | samples | R-precision top 1 | top 2 | top 3 | matching score |",
                 "|---|---|---|---|---|---|"]
        for s in self.stages.values():
            if s.skipped:
                lines.append(f"| {s.stage} | {s.num_samples} | {s.skipped} | | | |")
                continue
            rp = (["n/a (< 32 samples)", "", ""] if s.r_precision is None
                  else [f"{v:.3f}" for v in s.r_precision])
            lines.append(f"| {s.stage} | {s.num_samples} | {' | '.join(rp)} | "
                         f"{s.matching_score:.3f} |")
        lines.append("")
        lines.append(f"Text: {self.tagger}. Evaluator: {self.source}. R-precision over shuffled "
                     f"full batches of {BATCH_SIZE} (the last partial batch dropped); matching "
                     "score over all pairs.")
        return "\n".join(lines) + "\n"


def stage_scores(stage: str, text_embeddings: np.ndarray, motion_embeddings: np.ndarray,
                 seed: int = 0) -> StageScores:
    """R-precision and matching score of (N, 512) paired embeddings."""
    dist = matching_distances(text_embeddings, motion_embeddings)
    rp = r_precision(text_embeddings, motion_embeddings, seed=seed, top_k=TOP_K)
    return StageScores(stage=stage, num_samples=int(dist.shape[0]),
                       r_precision=None if rp is None else tuple(float(v) for v in rp),
                       matching_score=float(dist.mean()) if dist.size else None,
                       matching_distance=tuple(float(d) for d in dist))


def _tagger(captions: Sequence[CaptionInput]) -> str:
    stored = [caption_tokens(c)[1] for c in captions]
    if all(stored):
        return TAGGER_STORED
    if not any(stored):
        return TAGGER_FALLBACK
    return f"{TAGGER_STORED} for {sum(stored)} of {len(stored)} captions, {TAGGER_FALLBACK} " \
           "for the rest"


def scores_with(evaluator: T2MEvaluator, captions: Sequence[CaptionInput],
                motions: Mapping[str, Sequence[np.ndarray | None]], seed: int = 0
                ) -> SemanticScores:
    """``semantic_scores`` with an evaluator already loaded.

    A stage whose motion list is not one per caption is skipped with the reason; a ``None``
    motion (e.g. a rollout that was not run) leaves its pair out of that stage.
    """
    texts = evaluator.text_embeddings(list(captions))
    stages: dict[str, StageScores] = {}
    for stage, clips in motions.items():
        if len(clips) != len(captions):
            stages[stage] = StageScores(stage, skipped=f"skipped, {len(clips)} motions for "
                                                       f"{len(captions)} captions")
            continue
        keep = [i for i, c in enumerate(clips) if c is not None]
        if not keep:
            stages[stage] = StageScores(stage, skipped="skipped, no motions")
            continue
        try:
            emb = evaluator.motion_embeddings([clips[i] for i in keep])
        except ValueError as exc:
            stages[stage] = StageScores(stage, skipped=f"skipped, a motion is unusable: {exc}")
            continue
        stages[stage] = stage_scores(stage, texts[keep], emb, seed)
    return SemanticScores(stages=stages, tagger=_tagger(captions), source=evaluator.source)


def semantic_scores(captions: list[str], motions: dict[str, list[np.ndarray]],
                    files: Path | None, seed: int = 0) -> SemanticScores:
    """R-precision (top 1, 2, 3) and matching score of ``captions`` against each stage.

    Args:
        captions: N free captions, or HumanML3D ``texts/`` lines (``caption#tokens#...``).
        motions: stage name (``STAGES``) -> N motions, the i-th paired with ``captions[i]``:
            (T, 22, 3) m, Z-up, 20 fps joints (G1 stages projected with
            ``s3.g1_joints22.qpos_to_joints22``).
        files: the evaluator folder (``s3.t2m_evaluator.locate_files``); None reads
            ``$S3_T2M_EVALUATOR``.
        seed: the shuffle of the R-precision batches.
    Returns:
        ``SemanticScores``; with ``skipped`` set (and per-stage entries saying so) when the
        files are absent or unusable.
    """
    try:
        evaluator = load_evaluator(files)
    except EvaluatorUnavailable as exc:
        reason = str(exc)
        return SemanticScores(stages={s: StageScores(s, skipped=reason) for s in motions},
                              skipped=reason)
    return scores_with(evaluator, captions, motions, seed)


def matching_distance(caption: CaptionInput, joints22: np.ndarray,
                      evaluator: T2MEvaluator) -> float:
    """Evaluator distance between a caption and a (T, 22, 3) m Z-up 20 fps motion (lower is
    a better match): the selection rule's semantic term."""
    return evaluator.matching_distance(caption, joints22)
