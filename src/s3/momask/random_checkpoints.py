"""Random-weight MoMask checkpoints and CLIP files in the official formats, for tests and the
benchmark (the real weights cannot be downloaded here).

``write_checkpoint_tree(root)`` writes the released tree (folder names, ``opt.txt`` files with
the released options, ``torch.save`` dicts under the released keys with epoch counters,
float64 ``meta/mean.npy`` and ``meta/std.npy``), full size unless told otherwise.
``write_clip(path)`` writes a CLIP with OpenAI's state-dict names as a TorchScript archive, like
OpenAI's ``ViT-B-32.pt`` (float16 tensors plus the ``input_resolution``, ``context_length`` and
``vocab_size`` entries); ``size="tiny"`` keeps the vocabulary and 77-token context but shrinks
the widths so tests stay fast.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from s3.momask.checkpoints import LENGTH_NAME, MODEL_NAME, RES_NAME, VQ_NAME
from s3.momask.length_estimator import LengthEstimator
from s3.momask.mask_transformer import MaskTransformer
from s3.momask.residual_transformer import ResidualTransformer
from s3.momask.rvq import RVQVAE, RVQConfig
from s3.momask.transformer_config import TransformerConfig

# The released opt.txt contents (as committed with the checkpoints, research/momask.md 1.2-1.4).
VQ_OPT: dict[str, object] = {
    "batch_size": 256, "checkpoints_dir": "./checkpoints", "code_dim": 512, "commit": 0.02,
    "dataset_name": "t2m", "depth": 3, "dilation_growth_rate": 3, "down_t": 2,
    "eval_every_e": 1, "feat_bias": 5, "gamma": 0.05, "gpu_id": 0, "is_continue": False,
    "is_train": True, "log_every": 10, "loss_vel": 0.5, "lr": 0.0002,
    "lr_scheduler": "[150000, 250000]", "max_epoch": 50, "mu": 0.99, "name": VQ_NAME,
    "nb_code": 512, "num_quantizers": 6, "output_emb_width": 512, "quantize_dropout_prob": 0.2,
    "recons_loss": "l1_smooth", "save_every_e": 2, "save_latest": 500, "shared_codebook": False,
    "stride_t": 2, "vq_act": "relu", "vq_norm": "None", "warm_up_iter": 2000,
    "weight_decay": 0.0, "width": 512, "window_size": 64}
MODEL_OPT: dict[str, object] = {
    "batch_size": 64, "checkpoints_dir": "./checkpoints", "cond_drop_prob": 0.1,
    "dataset_name": "t2m", "dropout": 0.2, "eval_every_e": 10, "ff_size": 1024,
    "fix_token_emb": False, "gamma": 0.1, "gpu_id": 1, "gumbel_sample": False,
    "is_continue": False, "is_train": True, "latent_dim": 384, "log_every": 50, "lr": 0.0002,
    "max_epoch": 500, "max_motion_length": 196, "milestones": "[50000]", "n_heads": 6,
    "n_layers": 8, "name": MODEL_NAME, "save_latest": 500, "seed": 3407, "unit_length": 4,
    "vq_name": VQ_NAME, "warm_up_iter": 2000}
RES_OPT: dict[str, object] = {
    **MODEL_OPT, "cond_drop_prob": 0.2, "gpu_id": 2, "force_mask": False, "is_continue": True,
    "is_v2": False, "name": RES_NAME, "share_weight": True}
del RES_OPT["fix_token_emb"]


def write_opt(path: Path, options: dict[str, object]) -> None:
    """An ``opt.txt`` as the release's BaseOptions writes it (sorted ``key: value`` lines)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["------------ Options -------------"]
    lines += [f"{k}: {options[k]}" for k in sorted(options)]
    lines.append("-------------- End ----------------")
    path.write_text("\n".join(lines) + "\n")


def _randomise(module: nn.Module, gen: torch.Generator) -> None:
    """Normal(0, 0.02) weights (the release's init for linear and embedding layers), zero
    biases, unit LayerNorms, Normal(0, 1) codebooks; sinusoidal position buffers are kept."""
    with torch.no_grad():
        for sub in module.modules():
            for name, tensor in list(sub.named_parameters(recurse=False)) + \
                    list(sub.named_buffers(recurse=False)):
                if name == "pe":
                    continue
                if isinstance(sub, nn.LayerNorm):
                    tensor.fill_(1.0 if name == "weight" else 0.0)
                elif name == "bias" or name.endswith("_bias"):
                    tensor.zero_()
                elif name == "codebook":
                    tensor.copy_(torch.randn(tensor.shape, generator=gen))
                else:
                    tensor.copy_(torch.randn(tensor.shape, generator=gen) * 0.02)


def write_checkpoint_tree(root: str | Path, seed: int = 0, vq_opt: dict | None = None,
                          model_opt: dict | None = None, res_opt: dict | None = None) -> Path:
    """Write ``root/t2m/...`` (the released tree) with random weights; returns ``root``.

    Option overrides (e.g. smaller ``width``) give smaller models with the same layout.
    """
    root = Path(root)
    t2m = root / "t2m"
    gen = torch.Generator().manual_seed(seed)
    vq_o = {**VQ_OPT, **(vq_opt or {})}
    model_o = {**MODEL_OPT, **(model_opt or {})}
    res_o = {**RES_OPT, **(res_opt or {})}
    write_opt(t2m / VQ_NAME / "opt.txt", vq_o)
    write_opt(t2m / MODEL_NAME / "opt.txt", model_o)
    write_opt(t2m / RES_NAME / "opt.txt", res_o)

    vq = RVQVAE(RVQConfig.from_opt(vq_o))
    _randomise(vq, gen)
    mask = MaskTransformer(TransformerConfig.from_opts(model_o, vq_o))
    _randomise(mask, gen)
    res = ResidualTransformer(TransformerConfig.from_opts(res_o, vq_o))
    _randomise(res, gen)
    length = LengthEstimator(512, 50)
    _randomise(length, gen)
    # Stronger length logits so the random estimator does not sit at a uniform distribution.
    with torch.no_grad():
        length.output[11].weight.mul_(50.0)

    saves = [(vq, t2m / VQ_NAME / "model" / "net_best_fid.tar",
              {"vq_model": vq.state_dict(), "ep": 50, "total_it": 300000}),
             (mask, t2m / MODEL_NAME / "model" / "latest.tar",
              {"t2m_transformer": mask.state_dict(), "ep": 500, "total_it": 500000}),
             (res, t2m / RES_NAME / "model" / "net_best_fid.tar",
              {"res_transformer": res.state_dict(), "ep": 500, "total_it": 500000}),
             (length, t2m / LENGTH_NAME / "model" / "finest.tar",
              {"estimator": length.state_dict(), "epoch": 100, "niter": 100000})]
    for _, path, payload in saves:
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(payload, path)

    rng = np.random.default_rng(seed)
    meta = t2m / VQ_NAME / "meta"
    meta.mkdir(parents=True, exist_ok=True)
    mean = rng.normal(0.0, 0.05, 263)
    mean[3] = 0.95                      # root height, m: a standing pelvis
    std = np.full(263, 0.05)
    np.save(meta / "mean.npy", mean.astype(np.float64))
    np.save(meta / "std.npy", std.astype(np.float64))
    return root


class _Holder(nn.Module):
    """An empty module; tensors are attached under dotted names to build OpenAI's layout."""

    def forward(self) -> int:
        return 0


def _holder_with(state: dict[str, torch.Tensor]) -> nn.Module:
    top = _Holder()
    for name, tensor in state.items():
        *path, leaf = name.split(".")
        node = top
        for part in path:
            if not hasattr(node, part):
                node.add_module(part, _Holder())
            node = getattr(node, part)
        node.register_buffer(leaf, tensor)
    return top


CLIP_SIZES: dict[str, dict[str, int]] = {
    # OpenAI's ViT-B/32 (research/momask.md 1.7)
    "vit-b-32": {"text_width": 512, "text_layers": 12, "vision_width": 768, "vision_layers": 12,
                 "patch": 32, "image": 224},
    "tiny": {"text_width": 64, "text_layers": 2, "vision_width": 64, "vision_layers": 1,
             "patch": 32, "image": 64},
}


def write_clip(path: str | Path, size: str = "tiny", seed: int = 0) -> Path:
    """A random CLIP (embed_dim 512, vocabulary 49408, context 77) as OpenAI's TorchScript file."""
    import open_clip
    from open_clip.model import CLIPTextCfg, CLIPVisionCfg

    s = CLIP_SIZES[size]
    torch.manual_seed(seed)
    model = open_clip.CLIP(
        embed_dim=512, quick_gelu=True,
        vision_cfg=CLIPVisionCfg(layers=s["vision_layers"], width=s["vision_width"],
                                 patch_size=s["patch"], image_size=s["image"]),
        text_cfg=CLIPTextCfg(context_length=77, vocab_size=49408, width=s["text_width"],
                             heads=max(1, s["text_width"] // 64), layers=s["text_layers"]))
    state = {k: v.detach().half() for k, v in model.state_dict().items()}
    state.update(input_resolution=torch.tensor(s["image"]), context_length=torch.tensor(77),
                 vocab_size=torch.tensor(49408))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)   # TorchScript is what OpenAI ships
        torch.jit.save(torch.jit.script(_holder_with(state)), str(path))
    return path
