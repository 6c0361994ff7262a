"""Policies by name."""

from __future__ import annotations

from s3.g1_model import G1Model

from s3.policies.base import Policy, PolicyError

POLICIES = ("pd", "sonic", "wbc", "holosoma_wbt", "holosoma_loco")


def make_policy(name: str, sonic_model_dir: str = "", threads: int = 1,
                sonic_prune_encoder: bool = False, sonic_batch_models: bool = False,
                g1: G1Model | None = None) -> Policy:
    """The policy called ``name``; raises PolicyError naming the problem."""
    if name == "pd":
        from s3.policies.pd import PDPolicy
        return PDPolicy()
    if name == "sonic":
        if not sonic_model_dir:
            raise PolicyError("policy 'sonic' needs the folder of NVIDIA's model_encoder.onnx and "
                              "model_decoder.onnx (parameter sonic_model_dir); get them from "
                              "HuggingFace nvidia/GEAR-SONIC")
        from s3.policies.sonic import SonicPolicy
        return SonicPolicy(sonic_model_dir, threads=threads, prune_encoder=sonic_prune_encoder,
                           batch_fixed_models=sonic_batch_models)
    if name == "wbc":
        from s3.policies.wbc import WBCPolicy
        return WBCPolicy(g1)
    if name == "holosoma_wbt":
        from s3.policies.holosoma_wbt import HolosomaTrackerPolicy
        return HolosomaTrackerPolicy(g1=g1, threads=threads)
    if name == "holosoma_loco":
        from s3.policies.holosoma_loco import HolosomaLocoPolicy
        return HolosomaLocoPolicy(threads=threads)
    raise PolicyError(f"unknown policy {name!r}; known: {', '.join(POLICIES)}")
