"""MoMask's masked transformer: CLIP text feature -> base-layer motion tokens.

Token ids 0..num_tokens-1 are codes of the VQ's first layer, ``mask_id = num_tokens`` and
``pad_id = num_tokens + 1``. Generation is iterative masked decoding (research/momask.md 1.3):
start fully masked; at each of ``time_steps`` steps t in linspace(0, 1), re-mask the
round(cos(pi t / 2) * length) lowest-confidence tokens (at least one), predict them with
classifier-free guidance, keep the top 10 % of logits, sample, and score each new token by its
unguided-temperature softmax probability; tokens not re-masked this step keep score 1e5.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions.categorical import Categorical
from torch.nn import functional as F

from s3.momask.layers import (InputProcess, OutputProcess, PositionalEncoding,
                                        cosine_schedule, encoder_stack, gumbel_sample,
                                        lengths_to_mask, top_k)
from s3.momask.transformer_config import TransformerConfig


class MaskTransformer(nn.Module):
    """State-dict names as in the official ``latest.tar`` (``t2m_transformer``), CLIP excluded."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.mask_id = cfg.num_tokens
        self.pad_id = cfg.num_tokens + 1
        self.input_process = InputProcess(cfg.code_dim, cfg.latent_dim)
        self.position_enc = PositionalEncoding(cfg.latent_dim, cfg.dropout)
        self.seqTransEncoder = encoder_stack(cfg.latent_dim, cfg.n_heads, cfg.ff_size,
                                             cfg.n_layers, cfg.dropout)
        self.cond_emb = nn.Linear(cfg.clip_dim, cfg.latent_dim)
        self.output_process = OutputProcess(cfg.num_tokens, cfg.latent_dim)
        self.token_emb = nn.Embedding(cfg.num_tokens + 2, cfg.code_dim)

    def logits(self, ids: torch.Tensor, cond: torch.Tensor, padding: torch.Tensor) -> torch.Tensor:
        """ids (B, L) long, cond (B, clip_dim), padding (B, L) bool True = pad -> (B, num_tokens, L).

        The condition is one token in front (no position encoding), never masked.
        """
        x = self.position_enc(self.input_process(self.token_emb(ids)))   # (L, B, d)
        seq = torch.cat([self.cond_emb(cond)[None], x], dim=0)
        pad = torch.cat([torch.zeros_like(padding[:, :1]), padding], dim=1)
        return self.output_process(self.seqTransEncoder(seq, src_key_padding_mask=pad)[1:])

    def guided_logits(self, ids: torch.Tensor, cond: torch.Tensor, padding: torch.Tensor,
                      cond_scale: float) -> torch.Tensor:
        """Classifier-free guidance: uncond + (cond - uncond) * scale; uncond has a zero text."""
        cond_logits = self.logits(ids, cond, padding)
        if cond_scale == 1:
            return cond_logits
        uncond = self.logits(ids, torch.zeros_like(cond), padding)
        return uncond + (cond_logits - uncond) * cond_scale

    @torch.no_grad()
    def generate(self, cond: torch.Tensor, token_lens: torch.Tensor, time_steps: int,
                 cond_scale: float, temperature: float = 1.0, topk_filter_thres: float = 0.9,
                 gumbel: bool = False) -> torch.Tensor:
        """cond (B, clip_dim), token_lens (B,) long -> ids (B, max(token_lens)), -1 on padding.

        Random draws come from the global torch RNG in the released order.
        """
        seq_len = int(token_lens.max())
        padding = ~lengths_to_mask(token_lens, seq_len)
        ids = torch.where(padding, self.pad_id, self.mask_id)
        scores = torch.where(padding, 1e5, 0.0)
        for t in torch.linspace(0, 1, time_steps, device=cond.device):
            num_masked = torch.round(cosine_schedule(t) * token_lens).clamp(min=1)
            ranks = scores.argsort(dim=1).argsort(dim=1)
            is_mask = ranks < num_masked[:, None]
            ids = torch.where(is_mask, self.mask_id, ids)
            logits = self.guided_logits(ids, cond, padding, cond_scale).permute(0, 2, 1)
            filtered = top_k(logits, topk_filter_thres, dim=-1)
            if gumbel:
                pred = gumbel_sample(filtered, temperature, dim=-1)
            else:
                pred = Categorical(F.softmax(filtered / temperature, dim=-1)).sample()
            ids = torch.where(is_mask, pred, ids)
            scores = logits.softmax(dim=-1).gather(2, pred[..., None]).squeeze(-1)
            scores = scores.masked_fill(~is_mask, 1e5)
        return torch.where(padding, -1, ids)
