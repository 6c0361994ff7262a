"""MoMask text-to-motion, end to end: texts -> CLIP -> length -> tokens -> features -> joints.

The same steps, order of random draws and defaults as the release's ``gen_t2m.py``
(research/momask.md 1.1): lengths from the length estimator unless given; masked-transformer
decoding with ``time_steps`` 18, guidance 4, temperature 1, top 10 % of logits, multinomial
draws; residual layers with guidance 5 and temperature 1 (hard-coded in the release);
decoding, un-normalising with the VQ's mean/std, ``recover_from_ric``, and MoMask's foot-contact
IK refit (``foot_ik``). N samples of one prompt are one batch of N copies of the prompt, as the
release batches its prompt list; the torch RNG is seeded once per batch in a forked RNG state,
so the global state of the process is left as it was.

Seeding: ``sample(seed=S)`` equals the release run with ``torch.manual_seed(S)`` called right
before its length estimation (checked draw for draw against momask-codes on CPU: identical
CLIP features, lengths, all six token layers and decoded features). It is not the same as
``gen_t2m.py --seed S``, whose ``fixseed`` runs before the models are built, and building them
consumes random numbers (weight init, CLIP) on the CPU generator.

Deliberate differences from the release, all where it would fail: a drawn length of 0 tokens
becomes 1 (it cannot be decoded); a batch whose longest motion is 1 token runs (the release's
residual transformer raises); lengths above 196 frames are refused (never trained).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from s3.humanml3d_features import recover_from_ric
from s3.momask.checkpoints import (DIM_POSE, CheckpointError, CheckpointTree,
                                             load_into, load_model_state, load_normalisation,
                                             locate)
from s3.momask.clip_text import ClipTextEncoder
from s3.momask.foot_ik import refit_many_to_template
from s3.momask.length_estimator import LengthEstimator
from s3.momask.mask_transformer import MaskTransformer
from s3.momask.options import read_opt, require
from s3.momask.residual_transformer import ResidualTransformer
from s3.momask.rvq import RVQVAE, RVQConfig
from s3.momask.transformer_config import TransformerConfig

VQ_OPTIONS = ("nb_code", "code_dim", "output_emb_width", "down_t", "stride_t", "width", "depth",
              "dilation_growth_rate", "num_quantizers")
TRANSFORMER_OPTIONS = ("latent_dim", "ff_size", "n_layers", "n_heads", "dropout", "vq_name")
"""Options each released ``opt.txt`` must give (the loaders read them)."""

UNIT_LENGTH = 4
"""Frames per token (the VQ downsamples time by 4)."""
MAX_TOKENS = 49
"""HumanML3D's longest motion, 196 frames (9.8 s at 20 fps), in tokens."""
NUM_LENGTH_CLASSES = 200 // UNIT_LENGTH
"""The length estimator's classes: 0..49 tokens (get_opt's num_classes = 200 // unit_length)."""


@dataclass(frozen=True)
class SamplingSettings:
    """The release's sampling defaults (options/eval_option.py and gen_t2m.py)."""

    time_steps: int = 18
    cond_scale: float = 4.0
    temperature: float = 1.0
    topk_filter_thres: float = 0.9
    gumbel_sample: bool = False
    res_cond_scale: float = 5.0
    res_temperature: float = 1.0
    res_topk_filter_thres: float = 0.9
    """The release's residual layers always keep the top 10 % (``--topkr`` is base-only)."""
    foot_ik: bool = True
    """True: MoMask's foot-contact fix before the refit (its ``_ik`` output); False: the refit
    to the template skeleton alone (its plain output)."""
    ik_iterations: int = 100


@dataclass
class MomaskSamples:
    """One batch. Per sample k: ``num_frames[k]`` = 4 * ``token_lens[k]`` frames at 20 fps.

    Attributes:
        token_ids: (B, L, Q) long, all quantizer layers, -1 on padding.
        token_lens: (B,) tokens per sample.
        features: B arrays (T_k, 263), un-normalised HumanML3D features.
        joints: B arrays (T_k, 22, 3) m, Y-up, ``recover_from_ric`` of the features.
        refit: B arrays (T_k, 22, 3) m, Y-up, after the foot-IK refit (MoMask's saved joints).
        notes: B strings, what a user should know about a sample ("" when nothing).
    """

    token_ids: np.ndarray
    token_lens: np.ndarray
    features: list[np.ndarray] = field(default_factory=list)
    joints: list[np.ndarray] = field(default_factory=list)
    refit: list[np.ndarray] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def num_frames(self) -> np.ndarray:
        return self.token_lens * UNIT_LENGTH


class MomaskPipeline:
    """The four released networks, CLIP and the normalisation, on one torch device."""

    def __init__(self, vq: RVQVAE, mask: MaskTransformer, res: ResidualTransformer,
                 length: LengthEstimator, clip: ClipTextEncoder, mean: np.ndarray,
                 std: np.ndarray, device: str = "cpu") -> None:
        self.device = torch.device(device)
        self.vq, self.mask, self.res, self.length, self.clip = (
            m.to(self.device).eval() for m in (vq, mask, res, length, clip))
        self.mean, self.std = mean, std
        if self.device.type == "cuda":
            self.clip.half_like_openai()     # as the release runs CLIP on a GPU

    @classmethod
    def from_files(cls, checkpoints: str | Path | CheckpointTree, clip_file: str | Path,
                   device: str = "cpu") -> "MomaskPipeline":
        """Load the released tree under ``checkpoints`` (a folder, or one already located)
        and OpenAI's CLIP from ``clip_file``."""
        tree = checkpoints if isinstance(checkpoints, CheckpointTree) else locate(checkpoints)
        vq_opt, model_opt, res_opt = (read_opt(p) for p in
                                      (tree.vq_opt, tree.model_opt, tree.res_opt))
        require(vq_opt, VQ_OPTIONS, tree.vq_opt)
        require(model_opt, TRANSFORMER_OPTIONS, tree.model_opt)
        require(res_opt, TRANSFORMER_OPTIONS + ("share_weight",), tree.res_opt)
        if res_opt.get("vq_name") != model_opt.get("vq_name"):
            raise CheckpointError(f"{tree.res_opt} names VQ {res_opt.get('vq_name')!r} but "
                                  f"{tree.model_opt} names {model_opt.get('vq_name')!r}")
        vq = RVQVAE(RVQConfig.from_opt(vq_opt, dim_pose=DIM_POSE))
        load_into(vq, load_model_state(tree.vq_file, ("vq_model", "net")), tree.vq_file)
        mask = MaskTransformer(TransformerConfig.from_opts(model_opt, vq_opt))
        load_into(mask, load_model_state(tree.model_file, ("t2m_transformer", "trans")),
                  tree.model_file)
        res = ResidualTransformer(TransformerConfig.from_opts(res_opt, vq_opt))
        load_into(res, load_model_state(tree.res_file, ("res_transformer",)), tree.res_file)
        length = LengthEstimator(mask.cfg.clip_dim, NUM_LENGTH_CLASSES)
        load_into(length, load_model_state(tree.length_file, ("estimator",)), tree.length_file)
        clip = ClipTextEncoder.from_file(clip_file)
        if clip.embed_dim != mask.cfg.clip_dim:
            raise CheckpointError(f"{clip_file}: CLIP features are {clip.embed_dim}-d, the "
                                  f"transformers expect {mask.cfg.clip_dim}-d (ViT-B/32)")
        mean, std = load_normalisation(tree)
        return cls(vq, mask, res, length, clip, mean, std, device)

    @torch.no_grad()
    def sample_tokens(self, texts: list[str], seed: int, token_lens: list[int] | None,
                      settings: SamplingSettings) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
        """(B, L, Q) token ids and (B,) lengths for ``texts``, seeded; see the module doc."""
        # torch.manual_seed seeds every CUDA device too: fork them all so none is left changed.
        forked = list(range(torch.cuda.device_count())) if torch.cuda.is_available() else []
        notes = ["" for _ in texts]
        with torch.random.fork_rng(devices=forked):
            torch.manual_seed(seed)
            cond = self.clip(texts)
            if token_lens is None:
                lens = self.length.sample(cond)
                for k in torch.nonzero(lens == 0).flatten().tolist():
                    # The release does not guard this; a 0-token motion cannot be decoded.
                    notes[k] = "the length estimator drew 0 tokens; using 1 (0.2 s)"
                lens = lens.clamp(min=1)
            else:
                lens = torch.tensor(token_lens, dtype=torch.long, device=self.device)
            base = self.mask.generate(cond, lens, settings.time_steps, settings.cond_scale,
                                      settings.temperature, settings.topk_filter_thres,
                                      settings.gumbel_sample)
            ids = self.res.generate(base, cond, lens, settings.res_temperature,
                                    settings.res_topk_filter_thres, settings.res_cond_scale)
        return ids, lens, notes

    def sample(self, texts: list[str], seed: int, num_frames: list[int] | None = None,
               settings: SamplingSettings = SamplingSettings()) -> MomaskSamples:
        """One sample per text, as one batch. ``num_frames`` (20 fps) per text, or None to
        estimate lengths; given lengths are rounded down to whole tokens (as the release)."""
        token_lens = None
        if num_frames is not None:
            if len(num_frames) != len(texts):
                raise ValueError(f"{len(num_frames)} lengths for {len(texts)} texts")
            token_lens = [int(n) // UNIT_LENGTH for n in num_frames]
            bad = [n for n, t in zip(num_frames, token_lens) if not 1 <= t <= MAX_TOKENS]
            if bad:
                raise ValueError(f"motion length {bad[0]} frames is outside MoMask's "
                                 f"{UNIT_LENGTH}..{UNIT_LENGTH * MAX_TOKENS} frames "
                                 f"(0.2..{UNIT_LENGTH * MAX_TOKENS / 20:.1f} s)")
        ids, lens, notes = self.sample_tokens(list(texts), seed, token_lens, settings)
        with torch.no_grad():
            normalised = self.vq.decode(ids).cpu().numpy()          # (B, 4L, 263) float32
        data = normalised * self.std + self.mean                     # float64, as released
        out = MomaskSamples(token_ids=ids.cpu().numpy(), token_lens=lens.cpu().numpy(),
                            notes=notes)
        for k, frames in enumerate(out.num_frames):
            features = data[k, :frames]
            # The release recovers joints in float32 (torch .float()).
            out.features.append(features)
            out.joints.append(recover_from_ric(features.astype(np.float32), 22).astype(np.float64))
        out.refit = refit_many_to_template(out.joints, iterations=settings.ik_iterations,
                                           foot_ik=settings.foot_ik)
        return out


__all__ = ["MAX_TOKENS", "MomaskPipeline", "MomaskSamples", "SamplingSettings", "UNIT_LENGTH",
           "CheckpointTree"]
