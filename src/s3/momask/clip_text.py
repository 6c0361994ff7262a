"""CLIP ViT-B/32 text features for MoMask, from OpenAI's weights in a local file.

MoMask conditions on ``clip_model.encode_text(clip.tokenize(texts, truncate=True)).float()``:
the raw (not normalised) 512-d projection of the end-of-text token (research/momask.md 1.7).
Here open_clip (a maintained library on PyPI) provides the tokenizer (the same BPE vocabulary,
77-token context, truncation ending in the end-of-text token) and the CLIP model with QuickGELU,
which is OpenAI's architecture. On CPU the released code runs CLIP in float32 from OpenAI's
float16 weights; so does this. On a GPU the release casts CLIP's linear, convolution and
attention weights and projections to float16 with LayerNorm computed in float32
(``clip.model.convert_weights``); ``to_openai_half`` does the same, so GPU features match too.

Accepted files:

* OpenAI's ``ViT-B-32.pt`` (a TorchScript archive, as ``clip.load`` downloads it, sha256
  40d36571...950af): its ``state_dict()`` is read;
* a plain state dict with OpenAI's key names (``torch.save`` or ``.safetensors``), e.g.
  open_clip's copy of the ``openai`` weights.

The model's sizes are read off the tensors, so only a CLIP with OpenAI's layout loads; only
the text tower is built and loaded (MoMask uses nothing else).
"""

from __future__ import annotations

import warnings
import zipfile
from pathlib import Path

import torch
from torch import nn

OPENAI_VIT_B32_SHA256 = "40d365715913c9da98579312b702a82c18be219cc2a73407c4526f58eba950af"
"""sha256 of OpenAI's ViT-B-32.pt (the hash in its download address)."""

_NON_TENSOR_KEYS = ("input_resolution", "context_length", "vocab_size")


class ClipFileError(ValueError):
    """A CLIP file that cannot be used; the message names the file and the problem."""


def _is_torchscript(path: Path) -> bool:
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any(name.endswith("constants.pkl") or "/code/" in name
                   for name in archive.namelist())


def read_openai_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """The tensors of a CLIP file (TorchScript archive or state dict) under OpenAI's names."""
    path = Path(path)
    if not path.is_file():
        raise ClipFileError(f"CLIP weights not found: {path} (expected OpenAI's ViT-B-32.pt)")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file
            state = load_file(str(path), device="cpu")
        elif _is_torchscript(path):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", FutureWarning)   # OpenAI ships TorchScript
                state = torch.jit.load(str(path), map_location="cpu").state_dict()
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
            if isinstance(state, dict) and "state_dict" in state:
                state = state["state_dict"]
    except ClipFileError:
        raise
    except Exception as exc:  # torch raises many types for a corrupt archive
        raise ClipFileError(f"cannot read CLIP weights {path}: {exc}") from exc
    if not isinstance(state, dict):
        raise ClipFileError(f"{path} holds a {type(state).__name__}, not CLIP weights")
    state = {k.removeprefix("module."): v for k, v in state.items()
             if k not in _NON_TENSOR_KEYS}
    needed = ("token_embedding.weight", "positional_embedding", "text_projection",
              "ln_final.weight", "visual.conv1.weight")
    missing = [k for k in needed if k not in state]
    if missing:
        raise ClipFileError(f"{path} is not an OpenAI-layout CLIP ViT state dict "
                            f"(missing {', '.join(missing)})")
    return state


def _count_blocks(state: dict[str, torch.Tensor], prefix: str) -> int:
    return len({k[len(prefix):].split(".")[0] for k in state if k.startswith(prefix)})


def build_clip(state: dict[str, torch.Tensor]) -> nn.Module:
    """An open_clip CLIP (QuickGELU) sized from OpenAI-layout tensors, its text tower loaded
    strictly (every non-image tensor of the file, no more, no less); no image tower.

    The image tower is never used by MoMask, so it is built at a token size and dropped
    instead of being loaded (that saves ~1 GB at load time for ViT-B/32).
    """
    import open_clip
    from open_clip.model import CLIPTextCfg, CLIPVisionCfg

    text_width = state["ln_final.weight"].shape[0]
    text_cfg = CLIPTextCfg(
        context_length=state["positional_embedding"].shape[0],
        vocab_size=state["token_embedding.weight"].shape[0], width=text_width,
        heads=text_width // 64, layers=_count_blocks(state, "transformer.resblocks."))
    unused_vision = CLIPVisionCfg(layers=1, width=64, patch_size=32, image_size=32)
    model = open_clip.CLIP(embed_dim=state["text_projection"].shape[1],
                           vision_cfg=unused_vision, text_cfg=text_cfg, quick_gelu=True)
    model.visual = None
    text_state = {k: v for k, v in state.items() if not k.startswith("visual.")}
    own = set(model.state_dict())
    missing, unexpected = sorted(own - set(text_state)), sorted(set(text_state) - own)
    if missing or unexpected:
        raise ClipFileError(f"CLIP tensors do not match OpenAI's ViT layout: missing "
                            f"{missing[:5]}, unexpected {unexpected[:5]}")
    try:
        model.load_state_dict(text_state, strict=True)   # float16 -> float32 on copy
    except RuntimeError as exc:                           # a shape that does not fit
        raise ClipFileError(f"CLIP tensors do not match OpenAI's ViT layout: {exc}") from exc
    return model


class _Float32LayerNorm(nn.LayerNorm):
    """OpenAI CLIP's LayerNorm: normalises in float32, returns the input's dtype."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.float()).to(x.dtype)


def to_openai_half(model: nn.Module) -> nn.Module:
    """Cast ``model`` to float16 the way OpenAI's ``convert_weights`` does (in place)."""
    half_names = ("in_proj_weight", "q_proj_weight", "k_proj_weight", "v_proj_weight",
                  "in_proj_bias", "bias_k", "bias_v", "text_projection", "proj")
    for module in model.modules():
        if isinstance(module, (nn.Conv1d, nn.Conv2d, nn.Linear)):
            module.weight.data = module.weight.data.half()
            if module.bias is not None:
                module.bias.data = module.bias.data.half()
        for name in half_names:
            tensor = getattr(module, name, None)
            if isinstance(tensor, torch.Tensor):
                tensor.data = tensor.data.half()
        if type(module) is nn.LayerNorm:
            module.__class__ = _Float32LayerNorm
    return model


class ClipTextEncoder(nn.Module):
    """texts -> (B, embed_dim) float32 text features, exactly MoMask's ``encode_text``."""

    def __init__(self, clip: nn.Module) -> None:
        super().__init__()
        self.clip = clip.eval().requires_grad_(False)
        self.context_length = int(clip.context_length)

    @classmethod
    def from_file(cls, path: str | Path) -> "ClipTextEncoder":
        return cls(build_clip(read_openai_state_dict(path)))

    def half_like_openai(self) -> "ClipTextEncoder":
        """Run in float16 as the release does on a GPU (call after moving to the GPU)."""
        to_openai_half(self.clip)
        return self

    @property
    def embed_dim(self) -> int:
        return int(self.clip.text_projection.shape[1])

    @torch.no_grad()
    def forward(self, texts: list[str]) -> torch.Tensor:
        import open_clip
        device = self.clip.token_embedding.weight.device
        tokens = open_clip.tokenize(list(texts), context_length=self.context_length).to(device)
        return self.clip.encode_text(tokens, normalize=False).float()
