"""MoMask's residual transformer: base-layer tokens -> the remaining quantizer layers.

For layer q = 1..Q-1 it sums the embeddings of the tokens of layers 0..q-1, adds a condition
token (CLIP feature) and a layer token (one-hot q), and predicts layer q's tokens with
classifier-free guidance, top-k filtering and Gumbel-max sampling (research/momask.md 1.4).
With ``share_weight`` (the released ``_sw`` model) the output projection of layer q is the token
embedding of layer q: ``embed_proj_shared_weight`` holds layers 1..Q-2 for both roles,
``token_embed_weight_`` embeds layer 0 and ``output_proj_weight_`` projects layer Q-1.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from s3.momask.layers import (InputProcess, OutputProcess, PositionalEncoding,
                                        encoder_stack, gumbel_sample, lengths_to_mask, top_k)
from s3.momask.transformer_config import TransformerConfig


class ResidualTransformer(nn.Module):
    """State-dict names as in the official ``net_best_fid.tar`` (``res_transformer``)."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        if not cfg.share_weight:
            raise ValueError("only the released residual transformer (share_weight True) is "
                             "supported")
        self.cfg = cfg
        self.pad_id = cfg.num_tokens
        n_tok, q = cfg.num_tokens + 1, cfg.num_quantizers
        self.input_process = InputProcess(cfg.code_dim, cfg.latent_dim)
        self.position_enc = PositionalEncoding(cfg.latent_dim, cfg.dropout)
        self.seqTransEncoder = encoder_stack(cfg.latent_dim, cfg.n_heads, cfg.ff_size,
                                             cfg.n_layers, cfg.dropout)
        self.quant_emb = nn.Linear(q, cfg.latent_dim)
        self.cond_emb = nn.Linear(cfg.clip_dim, cfg.latent_dim)
        self.output_process = OutputProcess(cfg.code_dim, cfg.latent_dim)
        self.embed_proj_shared_weight = nn.Parameter(torch.zeros(q - 2, n_tok, cfg.code_dim))
        self.token_embed_weight_ = nn.Parameter(torch.zeros(1, n_tok, cfg.code_dim))
        self.output_proj_weight_ = nn.Parameter(torch.zeros(1, n_tok, cfg.code_dim))

    def token_embed_weight(self) -> torch.Tensor:
        """(Q-1, num_tokens+1, code_dim): entry i embeds the tokens of layer i."""
        return torch.cat([self.token_embed_weight_, self.embed_proj_shared_weight], dim=0)

    def output_proj_weight(self) -> torch.Tensor:
        """(Q-1, num_tokens+1, code_dim): entry q-1 projects onto the tokens of layer q."""
        return torch.cat([self.embed_proj_shared_weight, self.output_proj_weight_], dim=0)

    def logits(self, history: torch.Tensor, layer: int, cond: torch.Tensor,
               padding: torch.Tensor) -> torch.Tensor:
        """history (B, L, code_dim), cond (B, clip_dim), padding (B, L) -> (B, num_tokens+1, L)."""
        b = history.shape[0]
        qids = torch.full((b,), layer, dtype=torch.long, device=history.device)
        x = self.position_enc(self.input_process(history))
        q_token = self.quant_emb(F.one_hot(qids, self.cfg.num_quantizers).float())[None]
        seq = torch.cat([self.cond_emb(cond)[None], q_token, x], dim=0)
        # (The release slices padding[:, :2] here, which breaks for a 1-token motion.)
        pad = torch.cat([padding.new_zeros(b, 2), padding], dim=1)
        h = self.output_process(self.seqTransEncoder(seq, src_key_padding_mask=pad)[2:])
        weight = self.output_proj_weight()[qids - 1]                      # (B, n_tok, code_dim)
        return torch.einsum("bnc,bcs->bns", weight, h)

    def guided_logits(self, history: torch.Tensor, layer: int, cond: torch.Tensor,
                      padding: torch.Tensor, cond_scale: float) -> torch.Tensor:
        cond_logits = self.logits(history, layer, cond, padding)
        if cond_scale == 1:
            return cond_logits
        uncond = self.logits(history, layer, torch.zeros_like(cond), padding)
        return uncond + (cond_logits - uncond) * cond_scale

    @torch.no_grad()
    def generate(self, base_ids: torch.Tensor, cond: torch.Tensor, token_lens: torch.Tensor,
                 temperature: float = 1.0, topk_filter_thres: float = 0.9,
                 cond_scale: float = 5.0) -> torch.Tensor:
        """base_ids (B, L) with -1 on padding -> (B, L, Q) all layers, -1 on padding."""
        b, seq_len = base_ids.shape
        padding = ~lengths_to_mask(token_lens, seq_len)
        ids = torch.where(padding, self.pad_id, base_ids)
        layers = [ids]
        embed = self.token_embed_weight()
        history = torch.zeros(b, seq_len, self.cfg.code_dim, device=base_ids.device)
        for q in range(1, self.cfg.num_quantizers):
            history = history + embed[q - 1][ids]
            logits = self.guided_logits(history, q, cond, padding, cond_scale).permute(0, 2, 1)
            pred = gumbel_sample(top_k(logits, topk_filter_thres, dim=-1), temperature, dim=-1)
            ids = torch.where(padding, self.pad_id, pred)
            layers.append(ids)
        stacked = torch.stack(layers, dim=-1)
        # A sampled pad id (possible, never trained) decodes as no code, as in the release.
        return torch.where(stacked == self.pad_id, -1, stacked)
