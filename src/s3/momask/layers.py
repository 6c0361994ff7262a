"""Pieces both MoMask transformers share: token input, sinusoidal positions, output head, and
the sampling helpers (top-k filter, Gumbel-max, cosine mask schedule).

Attribute names (``poseEmbedding``, ``pe``, ``dense``, ``LayerNorm``, ``poseFinal``) are the
official checkpoints' state-dict names.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F


class InputProcess(nn.Module):
    """(B, L, in_dim) -> (L, B, latent_dim): seq-first, as the encoder stack expects."""

    def __init__(self, in_dim: int, latent_dim: int) -> None:
        super().__init__()
        self.poseEmbedding = nn.Linear(in_dim, latent_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.poseEmbedding(x.permute(1, 0, 2))


class PositionalEncoding(nn.Module):
    """Adds ``pe`` (max_len, 1, d), a saved buffer (sin on even, cos on odd channels)."""

    def __init__(self, d_model: int, dropout: float, max_len: int = 5000) -> None:
        super().__init__()
        self.dropout = nn.Dropout(dropout)
        position = torch.arange(max_len, dtype=torch.float32)[:, None]
        rate = torch.exp(torch.arange(0, d_model, 2).float() * (-math.log(10000.0) / d_model))
        pe = torch.zeros(max_len, d_model)
        pe[:, 0::2] = torch.sin(position * rate)
        pe[:, 1::2] = torch.cos(position * rate)
        self.register_buffer("pe", pe[:, None, :])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (L, B, d)."""
        return self.dropout(x + self.pe[: x.shape[0]])


class OutputProcess(nn.Module):
    """(L, B, latent_dim) -> (B, out_dim, L): dense, GELU, LayerNorm(eps 1e-12), linear."""

    def __init__(self, out_dim: int, latent_dim: int) -> None:
        super().__init__()
        self.dense = nn.Linear(latent_dim, latent_dim)
        self.LayerNorm = nn.LayerNorm(latent_dim, eps=1e-12)
        self.poseFinal = nn.Linear(latent_dim, out_dim)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        h = self.LayerNorm(F.gelu(self.dense(h)))
        return self.poseFinal(h).permute(1, 2, 0)


def encoder_stack(latent_dim: int, heads: int, ff_size: int, layers: int,
                  dropout: float) -> nn.TransformerEncoder:
    """Post-LN, seq-first GELU encoder: ``seqTransEncoder.layers.N.*`` in the checkpoints."""
    layer = nn.TransformerEncoderLayer(d_model=latent_dim, nhead=heads, dim_feedforward=ff_size,
                                       dropout=dropout, activation="gelu")
    # Nested tensors would change nothing numerically here but warn on every construction.
    return nn.TransformerEncoder(layer, num_layers=layers, enable_nested_tensor=False)


def lengths_to_mask(lengths: torch.Tensor, max_len: int) -> torch.Tensor:
    """(B,) lengths -> (B, max_len) bool, True inside each sequence."""
    return torch.arange(max_len, device=lengths.device)[None, :] < lengths[:, None]


def top_k(logits: torch.Tensor, keep_fraction_thres: float, dim: int = -1) -> torch.Tensor:
    """Keep the ceil((1 - thres) * n) largest logits along ``dim``; the rest become -inf."""
    k = math.ceil((1.0 - keep_fraction_thres) * logits.shape[dim])
    values, indices = logits.topk(k, dim=dim)
    return torch.full_like(logits, float("-inf")).scatter_(dim, indices, values)


def gumbel_sample(logits: torch.Tensor, temperature: float = 1.0, dim: int = -1) -> torch.Tensor:
    """argmax(logits / T + Gumbel noise), noise from the global torch RNG (uniform_ draws)."""
    noise = torch.zeros_like(logits).uniform_(0, 1)
    gumbel = -torch.log((-torch.log(noise.clamp(min=1e-20))).clamp(min=1e-20))
    return ((logits / max(temperature, 1e-10)) + gumbel).argmax(dim=dim)


def cosine_schedule(t: torch.Tensor) -> torch.Tensor:
    """Fraction of tokens still masked at decoding time t in [0, 1]: cos(pi t / 2)."""
    return torch.cos(t * math.pi * 0.5)
