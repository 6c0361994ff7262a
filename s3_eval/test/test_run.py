"""The evaluation runner: rows and arrays, independence of the worker count, resuming from the
cache, the real-motion control and bad input. Two prompts, N = 2."""

import dataclasses

import numpy as np
import pytest

from s3.errors import S3Error
from s3_eval.captions import labelled
from s3_eval.run import RunConfig, motion_seed, run
from s3_eval.table import (CachedSample, key_of, load_cached, save_sample, write_csv,
                           cache_path)

PROMPTS = [labelled(0, "a person waves with the right hand"), labelled(1, "a person jumps up")]
CONFIG = RunConfig(n=2)


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("w1")
    return out, run(PROMPTS, CONFIG, out, workers=1, progress=False)


def test_every_prompt_sample_and_retargeter_has_a_row_and_arrays(one_worker):
    out, rows = one_worker
    assert [(r.prompt_id, r.sample, r.seed, r.retargeter) for r in rows] == [
        (p, s, s, rt) for p in (0, 1) for s in (0, 1) for rt in ("direction", "position")]
    assert all(r.error == "" and r.source == "generated" and r.policy == "wbc" for r in rows)
    assert all(r.gate in ("PASS", "CAUTION", "REJECT") and np.isfinite(r.e) for r in rows)
    assert all(np.isfinite(r.k_peak_joint_rate) and r.k_min_pelvis_height > 0.3 for r in rows)
    assert rows[0].category == "upper-body" and rows[4].category == "ballistic"
    cached = load_cached(out / "cache", key_of(rows[0]))
    assert cached.joints_generated.shape[1:] == (22, 3)
    ref, sim = cached.qpos_reference, cached.qpos_rollout
    assert ref.shape[1] == 36 and sim.shape[1] == 36 and cached.fps == 50.0
    assert len(ref) >= len(sim) > 0 if not rows[0].upright else len(sim) == len(ref)
    # Both start in the default stance at the reference's first base position.
    np.testing.assert_allclose(sim[0, :2], ref[0, :2], atol=1e-9)
    np.testing.assert_allclose(sim[0, 7:], ref[0, 7:], atol=0.05)


def test_one_and_two_workers_give_identical_rows(one_worker, tmp_path):
    _, rows = one_worker
    two = run(PROMPTS, CONFIG, tmp_path, workers=2, progress=False)
    assert (write_csv(two, tmp_path / "two.csv").read_text()
            == write_csv(rows, tmp_path / "one.csv").read_text())


def test_a_cached_sample_is_not_recomputed_and_a_missing_one_is(one_worker, tmp_path):
    out, rows = one_worker
    cache = out / "cache"
    marked = load_cached(cache, key_of(rows[1]))
    save_sample(cache, dataclasses.replace(marked, row=dataclasses.replace(marked.row, e=123.0)))
    cache_path(cache, key_of(rows[6])).unlink()
    again = run(PROMPTS, CONFIG, out, workers=1, progress=False)
    assert again[1].e == 123.0                       # read from the cache, not rolled out again
    assert again[6] == rows[6]                       # recomputed, the same
    save_sample(cache, marked)


def test_the_real_motion_control_goes_through_the_file_backend(one_worker, tmp_path):
    out, rows = one_worker
    joints = load_cached(out / "cache", key_of(rows[0])).joints_generated
    motions = tmp_path / "motions"
    motions.mkdir()
    np.save(motions / "wave01.npy", joints[..., [1, 2, 0]])  # Z-up -> HumanML3D Y-up
    np.save(motions / "wave02.npy", joints[::-1][..., [1, 2, 0]])  # another motion, same caption
    prompts = [labelled(0, "a person waves with the right hand", motion="wave01"),
               labelled(1, "a person jumps up", motion="absent"),
               labelled(2, "a person waves with the right hand", motion="wave02")]
    config = dataclasses.replace(CONFIG, n=1, retargeters=("direction",), motions=str(motions))
    got = run(prompts, config, tmp_path / "out", workers=1, progress=False)
    real = [r for r in got if r.source == "real"]
    assert [(r.prompt_id, r.sample, r.seed) for r in real] == [
        (0, 0, motion_seed("wave01")), (2, 0, motion_seed("wave02"))]
    assert real[0].error == "" and real[0].gate == rows[0].gate
    assert real[0].e == pytest.approx(rows[0].e, abs=1e-6)  # the same motion, the same verdict
    assert real[1].error == "" and real[1].e != real[0].e    # its own motion, not the first's
    generated = [r for r in got if r.source == "generated"]
    assert generated[0] == dataclasses.replace(generated[2], prompt_id=0)  # one caption, one sample


@pytest.mark.parametrize("change, message", [
    ({"n": 0}, "at least 1 sample"),
    ({"retargeters": ("direction", "nope")}, "unknown retargeters"),
    ({"retargeters": ()}, "no retargeter"),
    ({"policy": "nope"}, "unknown policy"),
    ({"generator": "file"}, "real motions go through the file backend"),
    ({"motions": "/nonexistent/motions"}, "not a folder"),
])
def test_bad_configuration_is_refused_before_any_work(tmp_path, change, message):
    with pytest.raises(S3Error, match=message):
        run(PROMPTS, dataclasses.replace(CONFIG, **change), tmp_path, workers=1)
    assert not (tmp_path / "cache").exists()


def test_an_output_folder_of_another_generator_is_refused(one_worker):
    out, _ = one_worker
    with pytest.raises(S3Error, match="holds a run with generator 'procedural'"):
        run(PROMPTS, dataclasses.replace(CONFIG, generator="momask"), out, workers=1)


def test_a_real_motion_is_cut_to_its_captions_span():
    from s3.humanml3d import MotionClip
    from s3_eval.run import real_clip
    joints = np.zeros((60, 22, 3))
    joints[:, :, 0] = np.arange(60)[:, None] * 0.01        # walks along +X
    joints[:, 1, 1], joints[:, 2, 1] = 0.1, -0.1            # hips: left +Y (facing +X)
    joints[:, 16, 1], joints[:, 17, 1] = 0.2, -0.2          # shoulders
    joints[:, :, 2] = np.linspace(0.0, 1.0, 22)[None, :]
    clip = MotionClip(joints=joints)
    whole = real_clip(clip, labelled(0, "a person walks"))
    assert whole.joints.shape[0] == 60
    span = real_clip(clip, labelled(0, "a person walks", start_s=1.0, end_s=2.0))
    assert span.joints.shape[0] == 21                        # frames 20..40 at 20 fps
    np.testing.assert_allclose(span.joints[:, 0, 0], np.arange(21) * 0.01, atol=1e-12)
    with pytest.raises(S3Error, match="holds no motion"):
        real_clip(clip, labelled(0, "a person walks", start_s=5.0, end_s=9.0))
