"""Sizes of MoMask's two transformers, from their ``opt.txt`` plus the VQ's (as the released
loaders copy ``num_tokens``, ``code_dim`` and ``num_quantizers`` from the VQ options)."""

from __future__ import annotations

from dataclasses import dataclass

CLIP_DIM = 512
"""Width of the CLIP ViT-B/32 text feature both transformers are conditioned on."""


@dataclass(frozen=True)
class TransformerConfig:
    latent_dim: int = 384
    ff_size: int = 1024
    n_layers: int = 8
    n_heads: int = 6
    dropout: float = 0.2
    num_tokens: int = 512
    code_dim: int = 512
    num_quantizers: int = 6
    share_weight: bool = True
    clip_dim: int = CLIP_DIM

    @classmethod
    def from_opts(cls, model_opt: dict, vq_opt: dict) -> "TransformerConfig":
        return cls(latent_dim=int(model_opt["latent_dim"]), ff_size=int(model_opt["ff_size"]),
                   n_layers=int(model_opt["n_layers"]), n_heads=int(model_opt["n_heads"]),
                   dropout=float(model_opt["dropout"]), num_tokens=int(vq_opt["nb_code"]),
                   code_dim=int(vq_opt["code_dim"]),
                   num_quantizers=int(vq_opt["num_quantizers"]),
                   share_weight=bool(model_opt.get("share_weight", False)))
