"""The HumanML3D text-motion evaluator of Guo et al. 2022, loading the official files.

Networks (text-to-motion ``networks/modules.py``, research/momask.md 3.2), with the official
state-dict names (``finest.tar`` keys ``movement_encoder``, ``motion_encoder``,
``text_encoder``):

* ``MovementConvEncoder``: normalised features without the 4 foot contacts (T, 259) ->
  ``main`` = Conv1d(259, 512, 4, stride 2, pad 1), Dropout, LeakyReLU(0.2), Conv1d(512, 512,
  4, 2, 1), Dropout, LeakyReLU(0.2); ``out_net`` = Linear(512, 512): T/4 movement tokens.
* ``MotionEncoderBiGRU``: ``input_emb`` Linear(512, 1024), a bidirectional GRU(1024) from the
  learned initial state ``hidden`` (2, 1, 1024) over the ``T/4`` tokens, the last states of
  both directions concatenated, ``output_net`` = Linear(2048, 1024), LayerNorm, LeakyReLU(0.2),
  Linear(1024, 512).
* ``TextEncoderBiGRU``: word vector + ``pos_emb`` Linear(15, 300) of the POS one-hot,
  ``input_emb`` Linear(300, 512), a bidirectional GRU(512) from ``hidden`` (2, 1, 512) over the
  caption's tokens, ``output_net`` = Linear(1024, 512), LayerNorm, LeakyReLU(0.2),
  Linear(512, 512).

Files (a folder laid out as the official downloads unzip; see ``EvaluatorFiles``)::

    <root>/checkpoints/t2m/text_mot_match/model/finest.tar     (prepare/download_evaluator.sh)
    <root>/checkpoints/t2m/Comp_v6_KLD005/meta/mean.npy, std.npy
    <root>/glove/our_vab_data.npy, our_vab_words.pkl, our_vab_idx.pkl   (download_glove.sh)

Motion input: 263-d HumanML3D features (``s3.humanml3d_features``), normalised by the
Comp_v6_KLD005 mean and std, cut to a multiple of ``UNIT_LENGTH`` frames and at most
``MAX_MOTION_LENGTH`` (the official evaluation set crops at a random start; here from the first
frame, so scores are deterministic). Text input: ``s3.t2m_text`` (stored HumanML3D tokens used
as they are; free captions through the fallback tagger there).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from s3 import humanml3d as hm
from s3.humanml3d_features import FEATURE_DIM, joints_to_features
from s3.t2m_text import (POS_CATEGORIES, WORD_DIM, Caption, TextFileError, Token,
                         WordVectorizer, glove_files, parse_caption_line, tag_caption)

ENV_VAR = "S3_T2M_EVALUATOR"
"""Environment variable naming the evaluator folder when none is given."""

UNIT_LENGTH = 4
"""Frames per movement token (Comp_v6_KLD005 ``unit_length``)."""

MAX_MOTION_LENGTH = 196
"""Frames the evaluator reads at most (``max_motion_length``)."""

MOVEMENT_HIDDEN = 512
MOVEMENT_LATENT = 512
MOTION_HIDDEN = 1024
TEXT_HIDDEN = 512
EMBEDDING_DIM = 512
"""Sizes hard-coded by the official wrapper and Comp_v6_KLD005's ``opt.txt``."""

CONTACT_CHANNELS = 4
"""Trailing foot-contact channels the movement encoder does not read."""

WHERE_TO_GET = ("the official files come from text-to-motion's / MoMask's "
                "prepare/download_evaluator.sh and prepare/download_glove.sh; see the S3 README, "
                "'Semantic scores'")


class EvaluatorUnavailable(RuntimeError):
    """The evaluator's files are absent or unusable; the message says which and where."""


# --- networks ----------------------------------------------------------------------------------

def _output_net(width_in: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width_in, hidden), nn.LayerNorm(hidden), nn.LeakyReLU(0.2),
                         nn.Linear(hidden, out))


class MovementConvEncoder(nn.Module):
    """(B, T, 259) normalised features -> (B, T / 4, 512) movement tokens."""

    def __init__(self, input_size: int = FEATURE_DIM - CONTACT_CHANNELS,
                 hidden_size: int = MOVEMENT_HIDDEN, output_size: int = MOVEMENT_LATENT) -> None:
        super().__init__()
        self.main = nn.Sequential(
            nn.Conv1d(input_size, hidden_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2),
            nn.Conv1d(hidden_size, output_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2))
        self.out_net = nn.Linear(output_size, output_size)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.out_net(self.main(features.transpose(1, 2)).transpose(1, 2))


class _BiGRUEncoder(nn.Module):
    """Shared body of the two encoders: ``input_emb``, a bidirectional GRU started from the
    learned ``hidden``, the final states of both directions through ``output_net``."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__()
        self.input_emb = nn.Linear(input_size, hidden_size)
        self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
        self.output_net = _output_net(2 * hidden_size, hidden_size, output_size)
        self.hidden = nn.Parameter(torch.zeros(2, 1, hidden_size))

    def encode(self, inputs: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """(B, L, input) padded sequences with (B,) valid lengths -> (B, output)."""
        packed = pack_padded_sequence(self.input_emb(inputs), lengths.cpu(), batch_first=True,
                                      enforce_sorted=False)
        _, last = self.gru(packed, self.hidden.repeat(1, inputs.shape[0], 1))
        # Unsorting is done by the packing: ``last`` is in the input's batch order.
        return self.output_net(torch.cat([last[0], last[1]], dim=-1))


class MotionEncoderBiGRU(_BiGRUEncoder):
    """(B, T / 4, 512) movement tokens, (B,) token counts -> (B, 512) motion embeddings."""

    def __init__(self) -> None:
        super().__init__(MOVEMENT_LATENT, MOTION_HIDDEN, EMBEDDING_DIM)

    def forward(self, movements: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        return self.encode(movements, lengths)


class TextEncoderBiGRU(_BiGRUEncoder):
    """(B, L, 300) word vectors, (B, L, 15) POS one-hots, (B,) lengths -> (B, 512)."""

    def __init__(self) -> None:
        super().__init__(WORD_DIM, TEXT_HIDDEN, EMBEDDING_DIM)
        self.pos_emb = nn.Linear(len(POS_CATEGORIES), WORD_DIM)

    def forward(self, word_vectors: torch.Tensor, pos_onehot: torch.Tensor,
                lengths: torch.Tensor) -> torch.Tensor:
        return self.encode(word_vectors + self.pos_emb(pos_onehot), lengths)


# --- files -------------------------------------------------------------------------------------

CHECKPOINT = Path("text_mot_match") / "model" / "finest.tar"
META = Path("Comp_v6_KLD005") / "meta"
STATE_KEYS = ("movement_encoder", "motion_encoder", "text_encoder")


@dataclass(frozen=True)
class EvaluatorFiles:
    """Paths of the official evaluator files: ``t2m`` is the checkpoints' ``t2m`` folder,
    ``glove`` the GloVe folder."""

    t2m: Path
    glove: Path

    @property
    def checkpoint(self) -> Path:
        return self.t2m / CHECKPOINT

    @property
    def mean(self) -> Path:
        return self.t2m / META / "mean.npy"

    @property
    def std(self) -> Path:
        return self.t2m / META / "std.npy"

    def paths(self) -> list[Path]:
        return [self.checkpoint, self.mean, self.std, *glove_files(self.glove)]

    def missing(self) -> list[Path]:
        return [p for p in self.paths() if not p.is_file()]


def locate_files(root: str | Path | None = None) -> EvaluatorFiles:
    """The evaluator files under ``root`` (default: ``$S3_T2M_EVALUATOR``).

    ``root`` may hold ``checkpoints/t2m`` and ``glove`` (the official layout), or be the
    ``checkpoints`` or ``t2m`` folder itself with ``glove`` beside ``checkpoints``. Raises
    EvaluatorUnavailable("skipped, files absent at <path>: ...") listing what is missing.
    """
    if root is None or not str(root):
        root = os.environ.get(ENV_VAR, "")
        if not root:
            raise EvaluatorUnavailable(
                f"skipped, no evaluator folder given (argument or ${ENV_VAR}); {WHERE_TO_GET}")
    root = Path(root).expanduser()
    t2m_options = [root / "checkpoints" / "t2m", root / "t2m", root]
    t2m = next((p for p in t2m_options if (p / CHECKPOINT).is_file()), t2m_options[0])
    glove_options = [root / "glove", t2m.parent.parent / "glove", t2m.parent / "glove"]
    glove = next((p for p in glove_options if glove_files(p)[0].is_file()), glove_options[0])
    files = EvaluatorFiles(t2m, glove)
    missing = files.missing()
    if missing:
        raise EvaluatorUnavailable(
            f"skipped, files absent at {root}: "
            + ", ".join(_shown(p, root) for p in missing)
            + f" ({len(missing)} of {len(files.paths())}); {WHERE_TO_GET}")
    return files


def _shown(path: Path, root: Path) -> str:
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


def _load_strict(module: nn.Module, state: object, key: str, path: Path) -> None:
    """``module.load_state_dict(state)`` with every missing, extra or misshapen tensor named."""
    if not isinstance(state, dict):
        raise EvaluatorUnavailable(f"{path}: {key!r} holds a {type(state).__name__}, "
                                   "expected a state dict")
    own = module.state_dict()
    problems = [f"missing {k}" for k in own if k not in state]
    problems += [f"unexpected {k}" for k in state if k not in own]
    problems += [f"{k} is {tuple(state[k].shape)}, expected {tuple(v.shape)}"
                 for k, v in own.items() if k in state and tuple(state[k].shape) != tuple(v.shape)]
    if problems:
        raise EvaluatorUnavailable(f"{path}: {key} does not match the official "
                                   f"{type(module).__name__}: " + "; ".join(problems[:6]))
    module.load_state_dict(state, strict=True)


def _load_vector(path: Path) -> np.ndarray:
    arr = np.load(path, allow_pickle=False)
    if arr.shape != (FEATURE_DIM,) or not np.isfinite(arr).all():
        raise EvaluatorUnavailable(f"{path}: expected ({FEATURE_DIM},) finite values, got "
                                   f"shape {arr.shape}")
    return arr.astype(np.float64)


# --- the evaluator -----------------------------------------------------------------------------

CaptionInput = str | Caption | Sequence[Token]
"""A free caption, a HumanML3D ``caption#tokens[#start#end]`` line, a ``Caption``, or tokens."""


def caption_tokens(caption: CaptionInput, vocabulary: WordVectorizer | None = None
                   ) -> tuple[tuple[Token, ...], bool]:
    """(tokens, whether they are stored spaCy tokens) of a caption input.

    A string with a ``#`` is read as a HumanML3D ``texts/`` line and its stored tokens are used
    exactly; any other string goes through the fallback tagger ``s3.t2m_text.tag_caption``.
    """
    if isinstance(caption, Caption):
        return caption.tokens, True
    if isinstance(caption, str):
        if "#" in caption:
            return parse_caption_line(caption).tokens, True
        return tag_caption(caption, vocabulary), False
    return tuple((str(w), str(p)) for w, p in caption), True


def motion_features(joints22: np.ndarray) -> np.ndarray:
    """(T - 1, 263) HumanML3D features of (T, 22, 3) m Z-up joints at 20 fps (the contract of
    ``s3.humanml3d``), put on HumanML3D's skeleton first (``uniform_skeleton``, as HumanML3D
    does for every clip: G1 projections have the robot's proportions)."""
    return joints_to_features(hm.zup_to_yup(np.asarray(joints22, dtype=np.float64)),
                              retarget=True)


class T2MEvaluator:
    """The three official networks with their normalisation and vocabulary, on CPU, eval mode.

    Embeddings are float32 computations returned as float64 numpy; the same input gives the
    same embedding whatever else is in the batch, to float32 rounding (each motion is padded
    to ``MAX_MOTION_LENGTH`` and each sequence packed to its own length).
    """

    def __init__(self, movement: MovementConvEncoder, motion: MotionEncoderBiGRU,
                 text: TextEncoderBiGRU, mean: np.ndarray, std: np.ndarray,
                 words: WordVectorizer, source: str = "") -> None:
        if (np.asarray(std) <= 0).any():
            raise EvaluatorUnavailable(f"{source}: the std file has non-positive entries")
        self.movement, self.motion, self.text = movement.eval(), motion.eval(), text.eval()
        self.mean, self.std = np.asarray(mean, np.float64), np.asarray(std, np.float64)
        self.words = words
        self.source = source

    @classmethod
    def from_files(cls, files: EvaluatorFiles) -> T2MEvaluator:
        """Load ``finest.tar`` (``torch.load(weights_only=True)``: tensors, numbers and the
        optimizer dicts it also holds; no code runs from the file), mean, std and GloVe."""
        try:
            ckpt = torch.load(files.checkpoint, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise EvaluatorUnavailable(f"cannot read {files.checkpoint}: {exc}") from exc
        if not isinstance(ckpt, dict) or any(k not in ckpt for k in STATE_KEYS):
            keys = sorted(ckpt)[:8] if isinstance(ckpt, dict) else type(ckpt).__name__
            raise EvaluatorUnavailable(f"{files.checkpoint} lacks the official keys "
                                       f"{', '.join(STATE_KEYS)} (has {keys})")
        nets = (MovementConvEncoder(), MotionEncoderBiGRU(), TextEncoderBiGRU())
        for net, key in zip(nets, STATE_KEYS):
            _load_strict(net, ckpt[key], key, files.checkpoint)
        try:
            words = WordVectorizer.from_folder(files.glove)
        except TextFileError as exc:
            raise EvaluatorUnavailable(str(exc)) from exc
        return cls(*nets, _load_vector(files.mean), _load_vector(files.std), words,
                   source=str(files.checkpoint))

    # --- text ---

    @torch.no_grad()
    def text_embeddings(self, captions: Sequence[CaptionInput]) -> np.ndarray:
        """(N, 512) embeddings of N captions (see ``caption_tokens`` for the accepted forms)."""
        if not captions:
            return np.zeros((0, EMBEDDING_DIM))
        encoded = [self.words.encode(caption_tokens(c, self.words)[0]) for c in captions]
        vecs = torch.from_numpy(np.stack([e.word_vectors for e in encoded])).float()
        pos = torch.from_numpy(np.stack([e.pos_onehot for e in encoded])).float()
        lengths = torch.tensor([e.length for e in encoded], dtype=torch.int64)
        return self.text(vecs, pos, lengths).double().numpy()

    # --- motion ---

    def normalised_input(self, features: np.ndarray) -> np.ndarray:
        """(L, 263) normalised features the encoder reads: L = the rows cut to a multiple of
        ``UNIT_LENGTH``, at most ``MAX_MOTION_LENGTH``, from the first row."""
        f = np.asarray(features, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != FEATURE_DIM:
            raise ValueError(f"features must be (T, {FEATURE_DIM}), got shape {f.shape}")
        if not np.isfinite(f).all():
            raise ValueError("features contain NaN or inf")
        length = min(f.shape[0], MAX_MOTION_LENGTH) // UNIT_LENGTH * UNIT_LENGTH
        if length == 0:
            raise ValueError(f"a motion needs at least {UNIT_LENGTH} feature rows "
                             f"({UNIT_LENGTH + 1} joint frames), got {f.shape[0]}")
        return (f[:length] - self.mean) / self.std

    @torch.no_grad()
    def feature_embeddings(self, features: Sequence[np.ndarray]) -> np.ndarray:
        """(N, 512) embeddings of N un-normalised (T_i, 263) feature arrays."""
        if not features:
            return np.zeros((0, EMBEDDING_DIM))
        inputs = [self.normalised_input(f) for f in features]
        # Zero padding in normalised space to MAX_MOTION_LENGTH, as the official evaluation set
        # pads: the second convolution's last token of a shorter clip reads the first padded
        # token, so the padded length is part of the official embedding.
        batch = np.zeros((len(inputs), MAX_MOTION_LENGTH, FEATURE_DIM), dtype=np.float32)
        for i, x in enumerate(inputs):
            batch[i, :x.shape[0]] = x
        movements = self.movement(torch.from_numpy(batch[..., :-CONTACT_CHANNELS]))
        tokens = torch.tensor([x.shape[0] // UNIT_LENGTH for x in inputs], dtype=torch.int64)
        return self.motion(movements, tokens).double().numpy()

    def motion_embeddings(self, joints: Sequence[np.ndarray]) -> np.ndarray:
        """(N, 512) embeddings of N (T_i, 22, 3) m Z-up 20 fps joint arrays."""
        return self.feature_embeddings([motion_features(j) for j in joints])

    # --- matching ---

    def matching_distances(self, caption: CaptionInput,
                           candidates: Sequence[np.ndarray]) -> np.ndarray:
        """(N,) distance between the caption's embedding and each candidate motion's
        ((T_i, 22, 3) m Z-up 20 fps joints); lower matches the caption better."""
        text = self.text_embeddings([caption])
        return np.linalg.norm(self.motion_embeddings(candidates) - text, axis=-1)

    def matching_distance(self, caption: CaptionInput, joints22: np.ndarray) -> float:
        """Distance between one caption and one (T, 22, 3) m Z-up 20 fps motion."""
        return float(self.matching_distances(caption, [joints22])[0])


def load_evaluator(files: str | Path | None = None) -> T2MEvaluator:
    """The evaluator from the folder ``files`` (default ``$S3_T2M_EVALUATOR``); raises
    EvaluatorUnavailable with the reason (files absent, or not the official format)."""
    return T2MEvaluator.from_files(locate_files(files))
