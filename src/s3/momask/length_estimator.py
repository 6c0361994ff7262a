"""MoMask's length estimator: CLIP text feature -> logits over motion lengths of 0..49 tokens.

An MLP 512 -> 512 -> 256 -> 128 -> 50 with LayerNorm and LeakyReLU(0.2) (research/momask.md
1.5); ``output.N.*`` are the official ``finest.tar`` (``estimator``) names. One token is
``unit_length`` = 4 frames at 20 fps, so the estimate spans 0 to 9.8 s.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions.categorical import Categorical
from torch.nn import functional as F


class LengthEstimator(nn.Module):
    def __init__(self, input_size: int = 512, num_classes: int = 50) -> None:
        super().__init__()
        self.output = nn.Sequential(
            nn.Linear(input_size, 512), nn.LayerNorm(512), nn.LeakyReLU(0.2), nn.Dropout(0.2),
            nn.Linear(512, 256), nn.LayerNorm(256), nn.LeakyReLU(0.2), nn.Dropout(0.2),
            nn.Linear(256, 128), nn.LayerNorm(128), nn.LeakyReLU(0.2),
            nn.Linear(128, num_classes))

    def forward(self, text_feature: torch.Tensor) -> torch.Tensor:
        """(B, 512) -> (B, num_classes) logits."""
        return self.output(text_feature)

    @torch.no_grad()
    def sample(self, text_feature: torch.Tensor) -> torch.Tensor:
        """(B, 512) -> (B,) long token counts, one Categorical draw each (global torch RNG)."""
        return Categorical(F.softmax(self(text_feature), dim=-1)).sample()
