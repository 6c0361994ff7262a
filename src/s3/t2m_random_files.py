"""Random-weight evaluator files in the official layout, for tests (the real ones cannot be
downloaded here).

``write_random_evaluator_files(root)`` writes what ``s3.t2m_evaluator.locate_files(root)``
expects, in the official formats: ``checkpoints/t2m/text_mot_match/model/finest.tar`` (a
``torch.save`` dict with ``movement_encoder``, ``motion_encoder``, ``text_encoder``, the two
encoders' Adam states ``opt_text_encoder`` / ``opt_motion_encoder``, ``epoch`` and ``iter``),
``Comp_v6_KLD005/meta/{mean,std}.npy`` (float64 (263,)) and ``glove/our_vab_data.npy``
((V, 300) float32), ``our_vab_words.pkl`` (a list starting sos, eos, unk) and
``our_vab_idx.pkl`` (word -> row).
"""

from __future__ import annotations

import pickle
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from s3.humanml3d_features import FEATURE_DIM, ROOT_Y
from s3.t2m_evaluator import (CHECKPOINT, META, MotionEncoderBiGRU, MovementConvEncoder,
                              TextEncoderBiGRU)
from s3.t2m_text import WORD_DIM, glove_files

TEST_WORDS: tuple[str, ...] = (
    "sos", "eos", "unk", "a", "the", "person", "man", "woman", "someone", "walk", "run", "jump",
    "turn", "wave", "kick", "squat", "sit", "stand", "bend", "raise", "lift", "step", "forward",
    "backward", "back", "left", "right", "around", "up", "down", "slowly", "quickly", "arm",
    "hand", "leg", "foot", "knee", "his", "her", "their", "with", "and", "then", "in", "on",
    "circle", "place", "while", "is", "walking", "kicks", "both", "two", "over", "head", "to")
"""The vocabulary of the random GloVe files: the official markers first (sos = 0, eos = 1,
unk = 2, as in ``our_vab_idx.pkl``), then words common in HumanML3D captions."""


def _randomise(module: nn.Module, gen: torch.Generator) -> None:
    """Xavier-normal weights and zero biases for linear and convolution layers (the official
    ``init_weight``), Normal(0, 1) learned initial states; GRUs keep torch's uniform init."""
    with torch.no_grad():
        for sub in module.modules():
            if isinstance(sub, (nn.Linear, nn.Conv1d)):
                fan_out, fan_in = sub.weight.shape[0], int(np.prod(sub.weight.shape[1:]))
                receptive = int(np.prod(sub.weight.shape[2:])) if sub.weight.dim() > 2 else 1
                std = float(np.sqrt(2.0 / (fan_in + fan_out * receptive)))
                sub.weight.copy_(torch.randn(sub.weight.shape, generator=gen) * std)
                sub.bias.zero_()
            elif isinstance(sub, nn.GRU):
                bound = 1.0 / np.sqrt(sub.hidden_size)
                for p in sub.parameters():
                    p.copy_((torch.rand(p.shape, generator=gen) * 2.0 - 1.0) * bound)
        if hasattr(module, "hidden"):
            module.hidden.copy_(torch.randn(module.hidden.shape, generator=gen))


def _adam_state(module: nn.Module) -> dict:
    """An optimizer ``state_dict`` as ``torch.optim.Adam`` saves it, without moment tensors
    (a fresh optimizer): the official file's extra keys, kept small."""
    return {"state": {}, "param_groups": [{
        "lr": 1e-4, "betas": (0.9, 0.999), "eps": 1e-8, "weight_decay": 0.0, "amsgrad": False,
        "params": list(range(len(list(module.parameters()))))}]}


def write_random_checkpoint(path: str | Path, seed: int = 0) -> Path:
    """A random ``finest.tar`` at ``path`` with the official keys (see the module doc)."""
    path = Path(path)
    gen = torch.Generator().manual_seed(seed)
    movement, motion, text = MovementConvEncoder(), MotionEncoderBiGRU(), TextEncoderBiGRU()
    for net in (movement, motion, text):
        _randomise(net, gen)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"movement_encoder": movement.state_dict(), "motion_encoder": motion.state_dict(),
                "text_encoder": text.state_dict(), "opt_text_encoder": _adam_state(text),
                "opt_motion_encoder": _adam_state(motion), "epoch": 300, "iter": 100000}, path)
    return path


def write_random_evaluator_files(root: str | Path, seed: int = 0,
                                 words: Sequence[str] = TEST_WORDS,
                                 checkpoint: bool = True) -> Path:
    """Write random evaluator files under ``root`` (official layout, see the module doc);
    returns ``root``. The checkpoint is about 87 MB, like the official one without its Adam
    moments; ``checkpoint=False`` writes only the normalisation and GloVe files."""
    root = Path(root)
    t2m = root / "checkpoints" / "t2m"
    if checkpoint:
        write_random_checkpoint(t2m / CHECKPOINT, seed)

    rng = np.random.default_rng(seed)
    (t2m / META).mkdir(parents=True, exist_ok=True)
    mean = rng.normal(0.0, 0.05, FEATURE_DIM)
    mean[ROOT_Y] = 0.92                 # m, a standing pelvis
    np.save(t2m / META / "mean.npy", mean.astype(np.float64))
    np.save(t2m / META / "std.npy", np.full(FEATURE_DIM, 0.1, dtype=np.float64))

    data, words_path, idx_path = glove_files(root / "glove")
    data.parent.mkdir(parents=True, exist_ok=True)
    vocabulary = list(dict.fromkeys(words))
    np.save(data, rng.normal(0.0, 0.4, (len(vocabulary), WORD_DIM)).astype(np.float32))
    with words_path.open("wb") as f:
        pickle.dump(vocabulary, f)
    with idx_path.open("wb") as f:
        pickle.dump({w: i for i, w in enumerate(vocabulary)}, f)
    return root
