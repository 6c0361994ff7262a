"""The "momask" backend: samples from MoMask with the released HumanML3D checkpoints.

Needs two local things (the README says where users get them):

* ``checkpoints``: the folder MoMask's ``prepare/download_models.sh`` unzips (``checkpoints``
  or its ``t2m`` subfolder), read unchanged (``s3.momask.checkpoints``);
* ``clip``: OpenAI's CLIP ``ViT-B-32.pt`` (``s3.momask.clip_text``).

N candidates of a request are one batch of N copies of the prompt, drawn with the request's
base seed, as MoMask's ``gen_t2m.py`` samples a prompt list: so the same (prompt, seed, N)
gives the same N clips, and candidate i is row i of that batch (every clip's ``seed`` is the
base seed). Lengths come from MoMask's length estimator, or from ``duration_s``.

Output: MoMask's saved joints (after its foot-contact IK refit), Y-up -> the contract of
``s3.humanml3d`` (Z-up, facing +X, frame-0 pelvis at the origin, grounded, 20 fps).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path

from s3.humanml3d import FPS, MotionClip, both_feet_off_ground, normalize, yup_to_zup
from s3.generation.base import GenerationError, GeneratorBackend
from s3.momask.checkpoints import CheckpointError, locate
from s3.momask.clip_text import OPENAI_VIT_B32_SHA256, ClipFileError
from s3.momask.options import OptionsError
from s3.momask.pipeline import MomaskPipeline, SamplingSettings


class MomaskBackend(GeneratorBackend):
    """MoMask inference on ``device`` ("cpu" or e.g. "cuda:0"); loads everything on creation.

    Raises GenerationError naming the missing or malformed files.
    """

    name = "momask"
    batched = True
    accepts_duration = True

    def __init__(self, checkpoints: str | Path = "", clip: str | Path = "", device: str = "cpu",
                 settings: SamplingSettings | None = None) -> None:
        self.settings = settings or SamplingSettings()
        problems = []
        tree = None
        try:
            tree = locate(checkpoints)
        except CheckpointError as exc:
            problems.append(str(exc))
        if not str(clip) or not Path(clip).expanduser().is_file():
            problems.append(f"CLIP weights {'not given' if not str(clip) else 'not found: ' + str(clip)}"
                            " (generator parameter momask_clip): expected OpenAI's ViT-B-32.pt "
                            f"(sha256 {OPENAI_VIT_B32_SHA256[:8]}...), as clip.load downloads it")
        if problems or tree is None:
            raise GenerationError("\n".join(problems))
        try:
            self.pipeline = MomaskPipeline.from_files(tree, Path(clip).expanduser(),
                                                      device=device)
        except (CheckpointError, ClipFileError, OptionsError) as exc:
            raise GenerationError(str(exc)) from exc
        except ValueError as exc:      # a released option this implementation does not support
            raise GenerationError(f"MoMask checkpoints {checkpoints}: {exc}") from exc
        self.lock = threading.Lock()   # one batch at a time on the shared models

    def generate(self, prompt: str, seed: int, duration_s: float | None = None) -> MotionClip:
        return self.generate_batch(prompt, [seed], duration_s)[0]

    def generate_batch(self, prompt: str, seeds: Sequence[int],
                       duration_s: float | None = None) -> list[MotionClip]:
        """len(seeds) clips of ``prompt`` as one batch seeded with ``seeds[0]``."""
        if not seeds:
            return []
        n = len(seeds)
        frames = None
        if duration_s is not None:
            frames = [int(round(duration_s * FPS))] * n
        try:
            with self.lock:
                samples = self.pipeline.sample([prompt] * n, seed=int(seeds[0]),
                                               num_frames=frames, settings=self.settings)
        except ValueError as exc:
            raise GenerationError(str(exc)) from exc
        clips = []
        for k in range(n):
            joints = normalize(yup_to_zup(samples.refit[k]))
            notes = [f"MoMask sample {k} of a batch of {n} (seed {seeds[0]}), "
                     f"{samples.num_frames[k]} frames"
                     + (" (length estimated)" if frames is None else "")]
            if samples.notes[k]:
                notes.append(samples.notes[k])
            clips.append(MotionClip(joints=joints, fps=FPS, generator=self.name,
                                    seed=int(seeds[0]), note="; ".join(notes),
                                    ballistic=both_feet_off_ground(joints)))
        return clips


__all__ = ["MomaskBackend"]
