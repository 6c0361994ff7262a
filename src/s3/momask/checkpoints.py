"""The released MoMask checkpoint tree, checked and loaded as it is shipped.

Users unzip MoMask's ``prepare/download_models.sh`` download (Google Drive, see the README) so
that one folder holds ``t2m/`` (research/momask.md 1.6)::

    <root>/t2m/rvq_nq6_dc512_nc512_noshare_qdp0.2/     opt.txt  meta/mean.npy  meta/std.npy
                                                       model/net_best_fid.tar
    <root>/t2m/t2m_nlayer8_nhead6_ld384_ff1024_cdp0.1_rvq6ns/   opt.txt  model/latest.tar
    <root>/t2m/tres_nlayer8_ld384_ff1024_rvq6ns_cdp0.2_sw/      opt.txt  model/net_best_fid.tar
    <root>/t2m/length_estimator/                       model/finest.tar

``<root>`` may be the ``checkpoints`` folder or its ``t2m`` folder. The VQ folder's name is read
from the masked transformer's ``opt.txt`` (``vq_name``), as the release does. Each ``.tar`` is
a ``torch.save`` dict: the model under ``vq_model`` (or ``net``), ``t2m_transformer`` (or
``trans``), ``res_transformer``, ``estimator``, plus epoch counters. They are read with
``torch.load(weights_only=True)``: tensors and numbers only, no code runs from the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from s3.momask.options import read_opt

MODEL_NAME = "t2m_nlayer8_nhead6_ld384_ff1024_cdp0.1_rvq6ns"
RES_NAME = "tres_nlayer8_ld384_ff1024_rvq6ns_cdp0.2_sw"
VQ_NAME = "rvq_nq6_dc512_nc512_noshare_qdp0.2"
LENGTH_NAME = "length_estimator"
DIM_POSE = 263
"""HumanML3D's feature width (dataset_name t2m)."""

WHERE_TO_GET = ("the official files come from MoMask's prepare/download_models.sh "
                "(github.com/EricGuo5513/momask-codes); see the S3 README, 'MoMask backend'")


class CheckpointError(ValueError):
    """A checkpoint folder or file that cannot be used; the message lists what is expected."""


@dataclass(frozen=True)
class CheckpointTree:
    """Paths of one MoMask HumanML3D checkpoint tree (``t2m`` folder)."""

    t2m: Path
    vq_name: str = VQ_NAME
    model_name: str = MODEL_NAME
    res_name: str = RES_NAME

    @property
    def model_opt(self) -> Path:
        return self.t2m / self.model_name / "opt.txt"

    @property
    def model_file(self) -> Path:
        return self.t2m / self.model_name / "model" / "latest.tar"

    @property
    def res_opt(self) -> Path:
        return self.t2m / self.res_name / "opt.txt"

    @property
    def res_file(self) -> Path:
        return self.t2m / self.res_name / "model" / "net_best_fid.tar"

    @property
    def vq_opt(self) -> Path:
        return self.t2m / self.vq_name / "opt.txt"

    @property
    def vq_file(self) -> Path:
        return self.t2m / self.vq_name / "model" / "net_best_fid.tar"

    @property
    def mean(self) -> Path:
        return self.t2m / self.vq_name / "meta" / "mean.npy"

    @property
    def std(self) -> Path:
        return self.t2m / self.vq_name / "meta" / "std.npy"

    @property
    def length_file(self) -> Path:
        return self.t2m / LENGTH_NAME / "model" / "finest.tar"

    def files(self) -> list[Path]:
        return [self.model_opt, self.model_file, self.res_opt, self.res_file, self.vq_opt,
                self.vq_file, self.mean, self.std, self.length_file]


def locate(root: str | Path) -> CheckpointTree:
    """The tree under ``root`` (``checkpoints`` or ``checkpoints/t2m``); raises CheckpointError
    listing every expected file that is missing."""
    if not str(root):
        raise CheckpointError("no MoMask checkpoint folder given (parameter momask_checkpoints); "
                              + WHERE_TO_GET)
    root = Path(root).expanduser()
    t2m = root if root.name == "t2m" or not (root / "t2m").is_dir() else root / "t2m"
    tree = CheckpointTree(t2m)
    if tree.model_opt.is_file():
        vq_name = str(read_opt(tree.model_opt).get("vq_name", VQ_NAME))
        tree = CheckpointTree(t2m, vq_name=vq_name)
    missing = [p for p in tree.files() if not p.is_file()]
    if missing:
        # Missing files first: a status message may be cut short, the list of what is needed
        # must survive.
        listing = "\n".join(f"  {p.relative_to(t2m)}" + ("" if p.is_file() else "   <- missing")
                            for p in tree.files())
        raise CheckpointError(
            f"MoMask checkpoint folder {t2m} is incomplete, missing "
            f"{', '.join(str(p.relative_to(t2m)) for p in missing)} ({len(missing)} of "
            f"{len(tree.files())} files); {WHERE_TO_GET}. Expected under {t2m}:\n{listing}")
    return tree


def load_model_state(path: Path, keys: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """The state dict stored under the first of ``keys`` present in checkpoint ``path``."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from exc
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"{path} holds a {type(ckpt).__name__}, expected a dict")
    for key in keys:
        if key in ckpt:
            return ckpt[key]
    raise CheckpointError(f"{path} has no model under {' or '.join(map(repr, keys))} "
                          f"(keys: {sorted(ckpt)[:10]})")


def load_into(module: nn.Module, state: dict[str, torch.Tensor], path: Path,
              ignore_prefix: str = "clip_model.") -> None:
    """Load ``state`` strictly (keys starting with ``ignore_prefix`` excepted: the release saves
    its transformers without CLIP and would accept them); shapes must match exactly."""
    state = {k: v for k, v in state.items() if not k.startswith(ignore_prefix)}
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = [f"{k} {tuple(state[k].shape)} (expected {tuple(own[k].shape)})"
             for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"missing {len(missing)}: {', '.join(missing[:5])}")
        if unexpected:
            parts.append(f"unexpected {len(unexpected)}: {', '.join(unexpected[:5])}")
        if wrong:
            parts.append(f"wrong shape {len(wrong)}: {', '.join(wrong[:3])}")
        raise CheckpointError(f"{path} does not match {type(module).__name__}: "
                              + "; ".join(parts))
    module.load_state_dict(state, strict=True)


def load_normalisation(tree: CheckpointTree, dim: int = DIM_POSE) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std), each (263,) float64 as shipped: features = normalised * std + mean."""
    mean, std = np.load(tree.mean), np.load(tree.std)
    for name, arr in (("mean", mean), ("std", std)):
        if arr.shape != (dim,) or not np.isfinite(arr).all():
            raise CheckpointError(f"{tree.mean.parent / (name + '.npy')}: expected ({dim},) "
                                  f"finite values, got shape {arr.shape}")
    return mean, std
