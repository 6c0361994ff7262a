"""The T2M evaluator (s3.t2m_evaluator) and the stage scores (s3.semantic_scores), on random-weight
files written in the official layout (s3.t2m_random_files)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from s3 import humanml3d as hm
from s3.humanml3d_features import FEATURE_DIM
from s3.semantic_scores import (STAGES, TAGGER_FALLBACK, TAGGER_STORED, matching_distance,
                                scores_with, semantic_scores)
from s3.t2m_evaluator import (CHECKPOINT, ENV_VAR, EvaluatorUnavailable, MotionEncoderBiGRU,
                              MovementConvEncoder, TextEncoderBiGRU, load_evaluator,
                              locate_files, motion_features)
from s3.t2m_metrics import matching_distances, r_precision
from s3.t2m_random_files import write_random_evaluator_files
from s3.generation import make_backend

PROMPTS = ("a person walks forward", "a person waves", "a person squats", "a person jumps",
           "a person turns around", "a person kicks", "a person stands still",
           "a person runs forward")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    torch.set_num_threads(1)
    return write_random_evaluator_files(tmp_path_factory.mktemp("t2m_eval"), seed=0)


@pytest.fixture(scope="module")
def evaluator(files):
    return load_evaluator(files)


@pytest.fixture(scope="module")
def clips():
    backend = make_backend("procedural")
    return [backend.generate(p, 0).joints for p in PROMPTS]


def test_state_dicts_have_the_official_names_and_shapes():
    # Key lists of the official finest.tar (research/momask_state_dict_keys.txt).
    movement = MovementConvEncoder().state_dict()
    motion = MotionEncoderBiGRU().state_dict()
    text = TextEncoderBiGRU().state_dict()
    assert (len(movement), len(motion), len(text)) == (6, 17, 19)
    assert movement["main.0.weight"].shape == (512, 259, 4)
    assert movement["main.3.weight"].shape == (512, 512, 4)
    assert movement["out_net.weight"].shape == (512, 512)
    assert motion["input_emb.weight"].shape == (1024, 512)
    assert motion["gru.weight_ih_l0_reverse"].shape == (3072, 1024)
    assert motion["output_net.0.weight"].shape == (1024, 2048)
    assert motion["output_net.3.weight"].shape == (512, 1024)
    assert motion["hidden"].shape == (2, 1, 1024)
    assert text["pos_emb.weight"].shape == (300, 15)
    assert text["input_emb.weight"].shape == (512, 300)
    assert text["gru.weight_hh_l0"].shape == (1536, 512)
    assert text["output_net.1.weight"].shape == (512,)
    assert text["hidden"].shape == (2, 1, 512)


def test_checkpoint_holds_the_official_keys(files):
    ckpt = torch.load(files / "checkpoints" / "t2m" / CHECKPOINT, weights_only=True)
    assert set(ckpt) == {"movement_encoder", "motion_encoder", "text_encoder",
                         "opt_text_encoder", "opt_motion_encoder", "epoch", "iter"}


def test_embedding_shapes(evaluator, clips):
    assert evaluator.text_embeddings(list(PROMPTS)).shape == (8, 512)
    assert evaluator.motion_embeddings(clips).shape == (8, 512)
    assert evaluator.text_embeddings([]).shape == (0, 512)


def test_embeddings_are_deterministic_across_loads_and_batches(files, evaluator, clips):
    again = load_evaluator(files)
    np.testing.assert_array_equal(evaluator.motion_embeddings(clips),
                                  again.motion_embeddings(clips))
    np.testing.assert_array_equal(evaluator.text_embeddings(PROMPTS),
                                  again.text_embeddings(PROMPTS))
    alone = evaluator.motion_embeddings(clips[3:4])[0]
    np.testing.assert_allclose(alone, evaluator.motion_embeddings(clips)[3], atol=1e-5)
    text_alone = evaluator.text_embeddings([PROMPTS[5]])[0]
    np.testing.assert_allclose(text_alone, evaluator.text_embeddings(PROMPTS)[5], atol=1e-5)


def test_unsorted_batches_equal_the_official_sorted_packing(evaluator):
    # The official code sorts a batch by length and packs it sorted; we pack unsorted.
    rng = np.random.default_rng(0)
    lengths = torch.tensor([3, 9, 5, 12])
    tokens = torch.from_numpy(rng.normal(size=(4, 12, 512))).float()
    with torch.no_grad():
        ours = evaluator.motion(tokens, lengths)
        order = torch.argsort(lengths, descending=True)
        net = evaluator.motion
        packed = torch.nn.utils.rnn.pack_padded_sequence(
            net.input_emb(tokens[order]), lengths[order], batch_first=True)
        _, last = net.gru(packed, net.hidden.repeat(1, 4, 1))
        sorted_out = net.output_net(torch.cat([last[0], last[1]], dim=-1))
    np.testing.assert_allclose(ours[order].numpy(), sorted_out.numpy(), atol=1e-5)


def test_stored_tokens_and_free_captions(evaluator):
    line = "a person walks forward#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0"
    tokens = (("a", "DET"), ("person", "NOUN"), ("walk", "VERB"), ("forward", "ADV"))
    a, b, c = evaluator.text_embeddings([line, tokens, "A person walks forward."])
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)       # the fallback tagger gets this one right
    d = evaluator.text_embeddings(["a person walks backward"])[0]
    assert np.linalg.norm(a - d) > 1e-3


def test_motion_input_is_cut_to_multiples_of_four_and_196_frames(evaluator):
    rng = np.random.default_rng(2)
    f = rng.normal(size=(230, FEATURE_DIM)) * 0.1
    assert evaluator.normalised_input(f).shape == (196, FEATURE_DIM)
    assert evaluator.normalised_input(f[:47]).shape == (44, FEATURE_DIM)
    e = evaluator.feature_embeddings([f, f[:196], f[:47], f[:44]])
    np.testing.assert_allclose(e[0], e[1], atol=1e-6)
    np.testing.assert_allclose(e[2], e[3], atol=1e-6)
    with pytest.raises(ValueError, match="at least 4 feature rows"):
        evaluator.feature_embeddings([f[:3]])
    with pytest.raises(ValueError, match=r"\(T, 263\)"):
        evaluator.feature_embeddings([f[:, :200]])


def test_motion_features_are_on_the_humanml3d_skeleton(clips):
    f = motion_features(clips[0] * 0.78)       # robot-sized: uniform_skeleton rescales it
    g = motion_features(clips[0])
    assert f.shape == (clips[0].shape[0] - 1, FEATURE_DIM)
    np.testing.assert_allclose(f[:, 4:67], g[:, 4:67], atol=2e-3)   # ric positions


def test_matching_distance_is_the_pair_distance(evaluator, clips):
    d = evaluator.matching_distances(PROMPTS[0], clips[:3])
    text = evaluator.text_embeddings([PROMPTS[0]])
    motion = evaluator.motion_embeddings(clips[:3])
    np.testing.assert_allclose(d, np.linalg.norm(motion - text, axis=1), atol=1e-9)
    assert matching_distance(PROMPTS[0], clips[1], evaluator) == pytest.approx(d[1])


def test_semantic_scores_on_a_constructed_batch(files, evaluator, clips):
    # 40 pairs: 8 prompts x 5; stage "executed" gets each clip mirrored in time.
    captions = list(PROMPTS) * 5
    generated = clips * 5
    executed = [c[::-1].copy() for c in generated]
    scores = semantic_scores(captions, {"generated": generated, "executed": executed}, files,
                             seed=7)
    assert scores.skipped == "" and scores.tagger == TAGGER_FALLBACK
    text = evaluator.text_embeddings(captions)
    for stage, motions in (("generated", generated), ("executed", executed)):
        s = scores.stages[stage]
        motion = evaluator.motion_embeddings(motions)
        want = matching_distances(text, motion)
        np.testing.assert_allclose(s.matching_distance, want, rtol=1e-6)
        assert s.matching_score == pytest.approx(want.mean(), rel=1e-6)
        np.testing.assert_allclose(s.r_precision, r_precision(text, motion, seed=7), atol=1e-12)
        assert s.num_samples == 40
    assert "| generated | 40 |" in scores.markdown()


def test_few_samples_give_no_r_precision(files, clips):
    scores = semantic_scores(list(PROMPTS), {"generated": clips}, files)
    s = scores.stages["generated"]
    assert s.r_precision is None and s.matching_score is not None and len(s.matching_distance) == 8
    assert "n/a (< 32 samples)" in scores.markdown()


def test_stage_problems_are_skips_not_errors(files, clips):
    stored = ["a person walks#a/DET person/NOUN walk/VERB#0.0#0.0"] * 2
    scores = semantic_scores(stored, {"generated": clips[:1], "reference": [clips[0], None],
                                      "executed": [None, None]}, files)
    assert scores.tagger == TAGGER_STORED
    assert scores.stages["generated"].skipped == "skipped, 1 motions for 2 captions"
    assert scores.stages["reference"].num_samples == 1
    assert scores.stages["executed"].skipped == "skipped, no motions"


def test_absent_files_skip_every_stage_with_the_path(tmp_path, monkeypatch, clips):
    monkeypatch.delenv(ENV_VAR, raising=False)
    scores = semantic_scores(["a person walks"], {s: clips[:1] for s in STAGES}, None)
    assert scores.skipped.startswith("skipped, no evaluator folder given")
    assert all(scores.stages[s].skipped == scores.skipped for s in STAGES)
    scores = semantic_scores(["a person walks"], {"generated": clips[:1]}, tmp_path)
    assert scores.skipped.startswith(f"skipped, files absent at {tmp_path}: ")
    assert "text_mot_match/model/finest.tar" in scores.skipped
    assert "our_vab_data.npy" in scores.skipped and "(6 of 6)" in scores.skipped
    assert scores.markdown().startswith("Semantic scores: skipped, files absent at")


def test_environment_variable_and_partial_trees(files, tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(files))
    assert locate_files(None).checkpoint.is_file()
    # The checkpoints folder itself, with glove beside it.
    assert locate_files(files / "checkpoints").glove == files / "glove"
    (tmp_path / "checkpoints" / "t2m").mkdir(parents=True)
    with pytest.raises(EvaluatorUnavailable, match=r"mean.npy.*\(6 of 6\)"):
        locate_files(tmp_path)


def test_malformed_checkpoints_are_named(files, tmp_path):
    import shutil
    shutil.copytree(files, tmp_path / "e")
    path = tmp_path / "e" / "checkpoints" / "t2m" / CHECKPOINT
    ckpt = torch.load(path, weights_only=True)
    ckpt["text_encoder"]["pos_emb.weight"] = torch.zeros(300, 14)
    torch.save(ckpt, path)
    with pytest.raises(EvaluatorUnavailable, match=r"text_encoder.*pos_emb.weight is \(300, 14\)"):
        load_evaluator(tmp_path / "e")
    del ckpt["motion_encoder"]
    torch.save(ckpt, path)
    with pytest.raises(EvaluatorUnavailable, match="lacks the official keys"):
        load_evaluator(tmp_path / "e")
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(EvaluatorUnavailable, match="cannot read"):
        load_evaluator(tmp_path / "e")
