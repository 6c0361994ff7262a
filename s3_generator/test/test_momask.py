"""The MoMask backend on random-weight checkpoints written in the released layout.

Checks: every key of every released file loads (and the key lists match the research list of
the release), shapes of each stage, seeded determinism, the length estimator's range, CLIP's
text tower against an independent forward pass, clear errors for missing or partial files,
and the generator output contract.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from s3 import humanml3d as h
from s3.generation import make_backend
from s3.generation.base import GenerationError
from s3.momask import checkpoints as ck
from s3.momask.clip_text import ClipFileError, ClipTextEncoder, read_openai_state_dict
from s3.momask.length_estimator import LengthEstimator
from s3.momask.mask_transformer import MaskTransformer
from s3.momask.options import OptionsError, read_opt
from s3.momask.pipeline import MomaskPipeline, SamplingSettings
from s3.momask.random_checkpoints import (MODEL_OPT, RES_OPT, VQ_OPT, write_checkpoint_tree,
                                                    write_clip, write_opt)
from s3.momask.residual_transformer import ResidualTransformer
from s3.momask.rvq import RVQVAE, RVQConfig
from s3.momask.transformer_config import TransformerConfig

KEYS_FILE = Path(__file__).resolve().parents[2].parent / "shared" / "research" / \
    "momask_state_dict_keys.txt"
PROMPT = "a person walks forward and waves"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("momask")
    write_checkpoint_tree(root / "checkpoints")
    clip = write_clip(root / "ViT-B-32.pt", size="tiny")
    return root / "checkpoints", clip


@pytest.fixture(scope="module")
def pipeline(files):
    return MomaskPipeline.from_files(*files)


def _modules():
    vq_cfg = RVQConfig.from_opt(VQ_OPT)
    return {
        "rvq": RVQVAE(vq_cfg),
        "mask": MaskTransformer(TransformerConfig.from_opts(MODEL_OPT, VQ_OPT)),
        "res": ResidualTransformer(TransformerConfig.from_opts(RES_OPT, VQ_OPT)),
        "length": LengthEstimator(512, 50),
    }


# Tensor counts and value totals of the released files (research/momask.md 1.6, key list).
RELEASED_SIZES = {"rvq": (72, 21_009_671), "mask": (108, 13_968_768), "res": (112, 15_284_224),
                  "length": (14, 435_122)}


@pytest.mark.parametrize("name", sorted(RELEASED_SIZES))
def test_modules_have_the_released_tensor_counts_and_sizes(name):
    state = _modules()[name].state_dict()
    count, values = RELEASED_SIZES[name]
    assert len(state) == count
    assert sum(t.numel() for t in state.values()) == values


def _research_key_lists() -> dict[str, dict[str, tuple[int, ...]]]:
    sections: dict[str, dict[str, tuple[int, ...]]] = {}
    current = None
    for line in KEYS_FILE.read_text().splitlines():
        if line.startswith("## "):
            current = line
            sections[current] = {}
        elif current and "\t" in line:
            key, shape = line.split("\t")
            sections[current][key] = tuple(int(x) for x in shape.strip("()").split(",") if x.strip())
    return sections


def test_state_dict_names_and_shapes_equal_the_release():
    if not KEYS_FILE.is_file():
        pytest.skip(f"{KEYS_FILE} not present (the research notes live beside the repository)")
    sections = _research_key_lists()
    which = {"rvq": "net_best_fid.tar  ckpt['vq_model']", "mask": "latest.tar",
             "res": "ckpt['res_transformer']", "length": "ckpt['estimator']"}
    for name, module in _modules().items():
        expected = next(v for k, v in sections.items() if which[name] in k)
        ours = {k: tuple(v.shape) for k, v in module.state_dict().items()}
        assert ours == expected, name


def test_random_tree_loads_every_key(files):
    tree = ck.locate(files[0])
    for path, keys, module in [(tree.vq_file, ("vq_model", "net"), _modules()["rvq"]),
                               (tree.model_file, ("t2m_transformer",), _modules()["mask"]),
                               (tree.res_file, ("res_transformer",), _modules()["res"]),
                               (tree.length_file, ("estimator",), _modules()["length"])]:
        ck.load_into(module, ck.load_model_state(path, keys), path)   # raises on any mismatch


def test_an_extra_missing_or_misshapen_key_is_named(tmp_path, files):
    tree = ck.locate(files[0])
    state = ck.load_model_state(tree.length_file, ("estimator",))
    module = LengthEstimator(512, 50)
    extra = dict(state, **{"output.99.weight": torch.zeros(1)})
    with pytest.raises(ck.CheckpointError, match=r"unexpected 1: output\.99\.weight"):
        ck.load_into(module, extra, tree.length_file)
    missing = {k: v for k, v in state.items() if k != "output.11.bias"}
    with pytest.raises(ck.CheckpointError, match=r"missing 1: output\.11\.bias"):
        ck.load_into(module, missing, tree.length_file)
    wrong = dict(state, **{"output.11.bias": torch.zeros(49)})
    with pytest.raises(ck.CheckpointError, match=r"output\.11\.bias \(49,\) \(expected \(50,\)\)"):
        ck.load_into(module, wrong, tree.length_file)


def test_opt_files_read_like_the_release(tmp_path):
    write_opt(tmp_path / "opt.txt", VQ_OPT)
    opt = read_opt(tmp_path / "opt.txt")
    assert opt["nb_code"] == 512 and isinstance(opt["nb_code"], int)
    assert opt["lr"] == 0.0002 and opt["shared_codebook"] is False
    assert opt["vq_norm"] == "None" and opt["lr_scheduler"] == "[150000, 250000]"
    (tmp_path / "bad.txt").write_text("------------ Options -------------\nno separator here\n")
    with pytest.raises(OptionsError, match=r"bad\.txt:2"):
        read_opt(tmp_path / "bad.txt")


def test_stage_shapes(pipeline):
    texts = [PROMPT, "a person jumps", "a person sits down"]
    cond = pipeline.clip(texts)
    assert cond.shape == (3, 512) and cond.dtype == torch.float32
    logits = pipeline.length(cond)
    assert logits.shape == (3, 50)
    lens = torch.tensor([10, 49, 3])
    torch.manual_seed(0)
    base = pipeline.mask.generate(cond, lens, time_steps=18, cond_scale=4.0)
    assert base.shape == (3, 49)
    for k, n in enumerate(lens.tolist()):
        assert (base[k, :n] >= 0).all() and (base[k, :n] < 512).all()
        assert (base[k, n:] == -1).all()
    ids = pipeline.res.generate(base, cond, lens, temperature=1.0, cond_scale=5.0)
    assert ids.shape == (3, 49, 6)
    assert torch.equal(ids[..., 0], base)
    for k, n in enumerate(lens.tolist()):
        assert (ids[k, n:] == -1).all() and (ids[k, :n] < 512).all()
    decoded = pipeline.vq.decode(ids)
    assert decoded.shape == (3, 196, 263)
    samples = pipeline.sample(texts, seed=1, num_frames=[40, 196, 12])
    assert [f.shape for f in samples.features] == [(40, 263), (196, 263), (12, 263)]
    assert [j.shape for j in samples.joints] == [(40, 22, 3), (196, 22, 3), (12, 22, 3)]
    assert [j.shape for j in samples.refit] == [(40, 22, 3), (196, 22, 3), (12, 22, 3)]
    assert samples.token_ids.shape == (3, 49, 6)


def test_vq_encode_then_decode_round_trips_codes(pipeline):
    # Decoding tokens and re-encoding them is not the identity for random weights, but
    # encoding a decoded motion must give valid codes of the right shape.
    ids = torch.randint(0, 512, (2, 10, 6))
    features = pipeline.vq.decode(ids)
    codes = pipeline.vq.encode(features)
    assert codes.shape == (2, 10, 6) and codes.min() >= 0 and codes.max() < 512


def test_missing_residual_layers_and_padding_decode_as_zero_codes(pipeline):
    ids = torch.randint(0, 512, (1, 5, 6))
    partial = ids.clone()
    partial[..., 3:] = -1
    assert torch.allclose(pipeline.vq.decode(partial), pipeline.vq.decode(ids[..., :3]))


def test_sampling_is_seeded_and_leaves_the_global_rng_alone(pipeline):
    torch.manual_seed(123)
    expected_next = torch.rand(3)
    torch.manual_seed(123)
    a = pipeline.sample([PROMPT] * 3, seed=7)
    assert torch.equal(torch.rand(3), expected_next)
    b = pipeline.sample([PROMPT] * 3, seed=7)
    c = pipeline.sample([PROMPT] * 3, seed=8)
    assert np.array_equal(a.token_ids, b.token_ids)
    assert all(np.array_equal(x, y) for x, y in zip(a.refit, b.refit))
    assert not np.array_equal(a.token_ids, c.token_ids)
    # Rows of one batch are independent samples.
    assert not np.array_equal(a.token_ids[0], a.token_ids[1])


def test_gumbel_and_settings_change_the_draws(pipeline):
    a = pipeline.sample([PROMPT] * 2, seed=3, num_frames=[80, 80])
    g = pipeline.sample([PROMPT] * 2, seed=3, num_frames=[80, 80],
                        settings=SamplingSettings(gumbel_sample=True))
    assert a.token_ids.shape == g.token_ids.shape
    assert not np.array_equal(a.token_ids, g.token_ids)


def test_length_estimator_range(pipeline):
    cond = pipeline.clip([PROMPT, "a person jumps"] * 16)
    probs = torch.softmax(pipeline.length(cond), dim=-1)
    assert probs.shape == (32, 50) and torch.allclose(probs.sum(-1), torch.ones(32))
    torch.manual_seed(0)
    draws = pipeline.length.sample(cond)
    assert draws.dtype == torch.long and draws.min() >= 0 and draws.max() <= 49
    samples = pipeline.sample([PROMPT] * 4, seed=5)
    assert ((samples.token_lens >= 1) & (samples.token_lens <= 49)).all()
    assert (samples.num_frames == 4 * samples.token_lens).all()
    assert all(j.shape[0] == n for j, n in zip(samples.refit, samples.num_frames))


def test_zero_token_draw_is_clamped_with_a_note(pipeline, monkeypatch):
    monkeypatch.setattr(pipeline.length, "sample", lambda cond: torch.zeros(len(cond), dtype=torch.long))
    samples = pipeline.sample([PROMPT], seed=0)
    assert samples.token_lens.tolist() == [1] and "drew 0 tokens" in samples.notes[0]


@pytest.mark.parametrize("frames", [0, 3, 200, 400])
def test_lengths_outside_momask_range_are_refused(pipeline, frames):
    with pytest.raises(ValueError, match="outside MoMask's 4..196 frames"):
        pipeline.sample([PROMPT], seed=0, num_frames=[frames])


def _reference_text_features(state: dict[str, torch.Tensor], tokens: torch.Tensor) -> torch.Tensor:
    """OpenAI CLIP's text tower written out from its tensors (pre-LN blocks, QuickGELU, causal
    mask, end-of-text pooling), independent of open_clip."""
    s = {k: v.float() for k, v in state.items()}
    width = s["ln_final.weight"].shape[0]
    heads = width // 64
    x = s["token_embedding.weight"][tokens] + s["positional_embedding"]
    n = x.shape[1]
    causal = torch.full((n, n), float("-inf")).triu(1)
    layers = len({k.split(".")[2] for k in s if k.startswith("transformer.resblocks.")})
    ln = torch.nn.functional.layer_norm
    for i in range(layers):
        p = f"transformer.resblocks.{i}."
        h = ln(x, (width,), s[p + "ln_1.weight"], s[p + "ln_1.bias"], 1e-5)
        q, k, v = (h @ s[p + "attn.in_proj_weight"].T + s[p + "attn.in_proj_bias"]).chunk(3, -1)
        split = lambda t: t.view(t.shape[0], n, heads, -1).transpose(1, 2)  # noqa: E731
        att = (split(q) @ split(k).transpose(-1, -2)) / math.sqrt(width // heads) + causal
        o = (att.softmax(-1) @ split(v)).transpose(1, 2).reshape(x.shape)
        x = x + o @ s[p + "attn.out_proj.weight"].T + s[p + "attn.out_proj.bias"]
        h = ln(x, (width,), s[p + "ln_2.weight"], s[p + "ln_2.bias"], 1e-5)
        h = h @ s[p + "mlp.c_fc.weight"].T + s[p + "mlp.c_fc.bias"]
        h = h * torch.sigmoid(1.702 * h)
        x = x + h @ s[p + "mlp.c_proj.weight"].T + s[p + "mlp.c_proj.bias"]
    x = ln(x, (width,), s["ln_final.weight"], s["ln_final.bias"], 1e-5)
    return x[torch.arange(x.shape[0]), tokens.argmax(-1)] @ s["text_projection"]


def test_clip_text_features_equal_openai_text_tower(files):
    import open_clip
    texts = [PROMPT, "A Person JUMPS!", "walk " * 90]        # the last one is truncated to 77
    encoder = ClipTextEncoder.from_file(files[1])
    ours = encoder(texts)
    tokens = open_clip.tokenize(texts)
    assert tokens.shape == (3, 77) and tokens[2, -1] == 49407       # truncated, ends in EOT
    assert tokens[0, 0] == 49406
    reference = _reference_text_features(read_openai_state_dict(files[1]), tokens)
    assert torch.allclose(ours, reference, atol=1e-4), (ours - reference).abs().max()
    assert encoder.clip.visual is None


def test_clip_state_dict_file_loads_like_the_torchscript_file(tmp_path, files):
    state = read_openai_state_dict(files[1])
    torch.save(state, tmp_path / "clip_state.pt")
    a = ClipTextEncoder.from_file(files[1])([PROMPT])
    b = ClipTextEncoder.from_file(tmp_path / "clip_state.pt")([PROMPT])
    assert torch.equal(a, b)


def test_bad_clip_files_are_named(tmp_path):
    with pytest.raises(ClipFileError, match="not found"):
        read_openai_state_dict(tmp_path / "nope.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ClipFileError, match="cannot read CLIP weights .*junk.pt"):
        read_openai_state_dict(tmp_path / "junk.pt")
    torch.save({"weight": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(ClipFileError, match="not an OpenAI-layout CLIP"):
        read_openai_state_dict(tmp_path / "other.pt")


def test_missing_folder_names_every_expected_file(tmp_path):
    with pytest.raises(ck.CheckpointError) as err:
        ck.locate(tmp_path / "checkpoints")
    message = str(err.value)
    for rel in ["t2m_nlayer8_nhead6_ld384_ff1024_cdp0.1_rvq6ns/model/latest.tar",
                "tres_nlayer8_ld384_ff1024_rvq6ns_cdp0.2_sw/model/net_best_fid.tar",
                "rvq_nq6_dc512_nc512_noshare_qdp0.2/meta/std.npy",
                "length_estimator/model/finest.tar"]:
        assert rel in message
    assert "(9 of 9 files)" in message and "download_models.sh" in message


def test_partial_folder_marks_only_the_missing_files(tmp_path, files):
    root = tmp_path / "checkpoints"
    shutil.copytree(files[0], root)
    (root / "t2m" / "length_estimator" / "model" / "finest.tar").unlink()
    with pytest.raises(ck.CheckpointError) as err:
        ck.locate(root / "t2m")                          # the t2m folder itself also works
    lines = [line for line in str(err.value).splitlines() if "<- missing" in line]
    assert lines == ["  length_estimator/model/finest.tar   <- missing"]


def test_backend_reports_checkpoints_and_clip_problems_in_one_error(tmp_path):
    with pytest.raises(GenerationError) as err:
        make_backend("momask", checkpoints=str(tmp_path), clip="")
    message = str(err.value)
    assert "latest.tar" in message and "CLIP weights not given" in message
    assert "momask_clip" in message


def test_backend_output_follows_the_generator_contract(files):
    backend = make_backend("momask", checkpoints=str(files[0]), clip=str(files[1]))
    assert backend.batched and backend.accepts_duration
    clips = backend.generate_batch(PROMPT, [11, 12, 13])
    assert len(clips) == 3
    for clip in clips:
        j = clip.joints
        assert j.ndim == 3 and j.shape[1:] == (22, 3) and j.shape[0] % 4 == 0
        assert clip.fps == 20.0 and clip.generator == "momask" and clip.seed == 11
        assert abs(j[0, h.PELVIS, 0]) < 1e-9 and abs(j[0, h.PELVIS, 1]) < 1e-9
        assert abs(j[0, list(h.FOOT_JOINTS), 2].min()) < 1e-9
        assert abs(h.facing_yaw(j[0])) < 1e-6
        h.validate(j)                       # human-sized bones (the template skeleton's)
        assert clip.ballistic.shape == (j.shape[0],)
    again = backend.generate_batch(PROMPT, [11, 12, 13])
    assert all(np.array_equal(a.joints, b.joints) for a, b in zip(clips, again))
    timed = backend.generate_batch(PROMPT, [0, 1], duration_s=3.0)
    assert [c.num_frames for c in timed] == [60, 60]
    with pytest.raises(GenerationError, match="outside MoMask"):
        backend.generate_batch(PROMPT, [0], duration_s=0.1)


@pytest.mark.parametrize("options, reason", [
    ({"duration_s": "3", "generator": "procedural"}, "procedural backend does not take duration_s"),
    ({"duration_s": "abc", "generator": "momask"}, "not a number"),
    ({"duration_s": "12", "generator": "momask"}, "outside 0.2..9.8 s"),
    ({"length": "3"}, "unknown request options ['length']; known: generator, duration_s"),
])
def test_request_duration_checks(options, reason):
    from s3_generator.requests import GeneratorLimits, check_request
    with pytest.raises(GenerationError) as err:
        check_request(PROMPT, 2, 0, options, GeneratorLimits())
    assert reason in str(err.value)


def test_request_duration_is_passed_for_momask():
    from s3_generator.requests import GeneratorLimits, check_request
    req = check_request(PROMPT, 2, 0, {"generator": "momask", "duration_s": "4.5"},
                        GeneratorLimits())
    assert req.backend == "momask" and req.duration_s == 4.5


def test_half_precision_clip_matches_the_release_gpu_layout(files):
    full = ClipTextEncoder.from_file(files[1])
    half = ClipTextEncoder.from_file(files[1]).half_like_openai()
    assert half.clip.token_embedding.weight.dtype == torch.float32       # embeddings stay
    assert half.clip.text_projection.dtype == torch.float16
    block = half.clip.transformer.resblocks[0]
    assert block.attn.in_proj_weight.dtype == torch.float16 and block.mlp.c_fc.weight.dtype == torch.float16
    assert block.ln_1.weight.dtype == torch.float32
    a, b = full([PROMPT]), half([PROMPT])
    assert b.dtype == torch.float32 and not torch.equal(a, b)
    assert torch.allclose(a, b, atol=2e-2)


def test_torch_stack_imports_after_mujoco_in_one_process():
    # torch's optional triton crashes a process that loaded mujoco first; the lock leaves it out.
    import subprocess
    import sys
    code = "import mujoco, open_clip, torch; print(torch.utils._triton.has_triton())"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "False"


def test_opt_file_without_a_needed_option_is_named(tmp_path, files):
    root = tmp_path / "checkpoints"
    shutil.copytree(files[0], root)
    opt = root / "t2m" / "rvq_nq6_dc512_nc512_noshare_qdp0.2" / "opt.txt"
    opt.write_text("\n".join(line for line in opt.read_text().splitlines()
                             if not line.startswith("nb_code:")) + "\n")
    with pytest.raises(GenerationError, match=r"opt\.txt: missing option\(s\) nb_code"):
        make_backend("momask", checkpoints=str(root), clip=str(files[1]))
