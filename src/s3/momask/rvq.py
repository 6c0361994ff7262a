"""MoMask's residual VQ-VAE: 263-d HumanML3D features <-> 6 layers of code indices per 4 frames.

Module and parameter names follow the official checkpoint (``encoder.model.*``,
``decoder.model.*``, ``quantizer.layers.N.codebook``), so its state dict loads with no missing
or unexpected key. Sizes come from the VQ's ``opt.txt`` (research/momask.md 1.2): for the
HumanML3D model ``nb_code = code_dim = width = 512``, ``down_t = 2`` (x4 in time), ``depth = 3``
residual blocks with dilations 9, 3, 1, ReLU, no normalisation, 6 quantizer layers.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class RVQConfig:
    """The VQ-VAE's sizes, from its ``opt.txt``."""

    dim_pose: int = 263
    nb_code: int = 512
    code_dim: int = 512
    output_emb_width: int = 512
    down_t: int = 2
    stride_t: int = 2
    width: int = 512
    depth: int = 3
    dilation_growth_rate: int = 3
    num_quantizers: int = 6

    @classmethod
    def from_opt(cls, opt: dict, dim_pose: int = 263) -> "RVQConfig":
        if str(opt.get("vq_act", "relu")) != "relu" or str(opt.get("vq_norm", "None")) != "None":
            raise ValueError("only the released VQ (vq_act relu, vq_norm None) is supported, got "
                             f"vq_act {opt.get('vq_act')!r}, vq_norm {opt.get('vq_norm')!r}")
        if opt.get("shared_codebook", False):
            raise ValueError("a shared-codebook VQ is not the released model (shared_codebook True)")
        return cls(dim_pose=dim_pose, nb_code=int(opt["nb_code"]), code_dim=int(opt["code_dim"]),
                   output_emb_width=int(opt["output_emb_width"]), down_t=int(opt["down_t"]),
                   stride_t=int(opt["stride_t"]), width=int(opt["width"]),
                   depth=int(opt["depth"]), dilation_growth_rate=int(opt["dilation_growth_rate"]),
                   num_quantizers=int(opt["num_quantizers"]))


class ResidualConvBlock(nn.Module):
    """x + conv1x1(relu(dilated conv3(relu(x)))); (B, C, T) -> (B, C, T). Dropout is train-only."""

    def __init__(self, channels: int, dilation: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv1d(channels, channels, 3, 1, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv1d(channels, channels, 1, 1, 0)
        self.dropout = nn.Dropout(0.2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv1(torch.relu(x))
        h = self.conv2(torch.relu(h))
        return x + self.dropout(h)


class ResidualStack(nn.Module):
    """``depth`` residual blocks, dilations growth**(depth-1) ... growth**0 (largest first)."""

    def __init__(self, channels: int, depth: int, growth: int) -> None:
        super().__init__()
        dilations = [growth ** d for d in range(depth)][::-1]
        self.model = nn.Sequential(*[ResidualConvBlock(channels, d) for d in dilations])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


class Encoder(nn.Module):
    """(B, dim_pose, T) -> (B, code_dim, T / stride_t**down_t)."""

    def __init__(self, cfg: RVQConfig) -> None:
        super().__init__()
        kernel, pad = cfg.stride_t * 2, cfg.stride_t // 2
        layers: list[nn.Module] = [nn.Conv1d(cfg.dim_pose, cfg.width, 3, 1, 1), nn.ReLU()]
        for _ in range(cfg.down_t):
            layers.append(nn.Sequential(
                nn.Conv1d(cfg.width, cfg.width, kernel, cfg.stride_t, pad),
                ResidualStack(cfg.width, cfg.depth, cfg.dilation_growth_rate)))
        layers.append(nn.Conv1d(cfg.width, cfg.output_emb_width, 3, 1, 1))
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


class Decoder(nn.Module):
    """(B, code_dim, L) -> (B, L * stride_t**down_t, dim_pose) (time last-but-one on output)."""

    def __init__(self, cfg: RVQConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Conv1d(cfg.output_emb_width, cfg.width, 3, 1, 1), nn.ReLU()]
        for _ in range(cfg.down_t):
            layers.append(nn.Sequential(
                ResidualStack(cfg.width, cfg.depth, cfg.dilation_growth_rate),
                nn.Upsample(scale_factor=2, mode="nearest"),
                nn.Conv1d(cfg.width, cfg.width, 3, 1, 1)))
        layers += [nn.Conv1d(cfg.width, cfg.width, 3, 1, 1), nn.ReLU(),
                   nn.Conv1d(cfg.width, cfg.dim_pose, 3, 1, 1)]
        self.model = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x).permute(0, 2, 1)


class Codebook(nn.Module):
    """One quantizer layer: ``codebook`` (nb_code, code_dim), a buffer (EMA-trained, not a param)."""

    def __init__(self, nb_code: int, code_dim: int) -> None:
        super().__init__()
        self.register_buffer("codebook", torch.zeros(nb_code, code_dim))

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """(N, code_dim) -> (N,) index of the nearest code by squared L2 distance."""
        codes_t = self.codebook.t()
        distance = ((x ** 2).sum(-1, keepdim=True) - 2 * x @ codes_t
                    + (codes_t ** 2).sum(0, keepdim=True))
        return distance.argmin(dim=-1)


class ResidualQuantizer(nn.Module):
    """``num_quantizers`` codebooks; each quantizes what the previous ones left."""

    def __init__(self, cfg: RVQConfig) -> None:
        super().__init__()
        self.layers = nn.ModuleList(Codebook(cfg.nb_code, cfg.code_dim)
                                    for _ in range(cfg.num_quantizers))

    @property
    def codebooks(self) -> torch.Tensor:
        """(Q, nb_code, code_dim)."""
        return torch.stack([layer.codebook for layer in self.layers])

    def codes_from_indices(self, indices: torch.Tensor) -> torch.Tensor:
        """(B, L, q<=Q) long, -1 = none -> (Q, B, L, code_dim); missing layers and -1 give zeros."""
        num_q = len(self.layers)
        if indices.shape[-1] < num_q:
            indices = nn.functional.pad(indices, (0, num_q - indices.shape[-1]), value=-1)
        books = self.codebooks                                   # (Q, C, D)
        idx = indices.permute(2, 0, 1)                           # (Q, B, L)
        absent = idx == -1
        codes = books[torch.arange(num_q)[:, None, None], idx.clamp(min=0)]  # (Q, B, L, D)
        return codes.masked_fill(absent[..., None], 0.0)

    def quantize(self, latent: torch.Tensor) -> torch.Tensor:
        """(B, code_dim, L) encoder output -> (B, L, Q) code indices."""
        b, d, length = latent.shape
        residual = latent.permute(0, 2, 1).reshape(b * length, d)
        indices = []
        for layer in self.layers:
            idx = layer.nearest(residual)
            residual = residual - layer.codebook[idx]
            indices.append(idx.view(b, length))
        return torch.stack(indices, dim=-1)


class RVQVAE(nn.Module):
    """Encoder, residual quantizer and decoder of MoMask's motion tokenizer."""

    def __init__(self, cfg: RVQConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg)
        self.decoder = Decoder(cfg)
        self.quantizer = ResidualQuantizer(cfg)

    @torch.no_grad()
    def encode(self, features: torch.Tensor) -> torch.Tensor:
        """(B, T, dim_pose) normalised features -> (B, T/4, Q) code indices."""
        return self.quantizer.quantize(self.encoder(features.permute(0, 2, 1).float()))

    @torch.no_grad()
    def decode(self, indices: torch.Tensor) -> torch.Tensor:
        """(B, L, Q) code indices (-1 = padding) -> (B, 4 L, dim_pose) normalised features."""
        summed = self.quantizer.codes_from_indices(indices).sum(dim=0)   # (B, L, D)
        return self.decoder(summed.permute(0, 2, 1))
