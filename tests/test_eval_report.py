"""The evaluation report on a hand-made table whose arms can be counted by hand.

Generated prompts (N = 8 samples, retargeters direction then position):

- P0 walks: direction sample 0 falls, 1..7 upright (CAUTION, sample 5 PASS); position: all fall.
- P1 waves: direction all fall; position only sample 3 upright (PASS).
- P2 squats (low pelvis): everything upright PASS, e = 0.100 + s / 1000 (direction),
  0.200 + s / 1000 (position).
- P3 lies down: excluded (all fall); in no rate.
- P4 jumps: everything falls; position sample 7's rollout failed.

A real-motion control, R10 walks: one sample, upright under direction, fallen under position.
Risk features: trunk lean 0.1 (7 - s), flight fraction 1 for a fall, 0 otherwise (a perfect
predictor); the others constant.
"""

from __future__ import annotations

import math

import pytest

from s3_eval.arms import UNION, choose, fitted_normalizer, group_prompts, summarize
from s3_eval.curves import best_of_n_curve
from s3_eval.fall_prediction import COMBINED, fall_aurocs
from s3_eval.fidelity import executed_distance
from s3_eval.report import evaluate_source, write_report
from s3_eval.semantic import SemanticDistances, semantic_distances
from s3_eval.table import SampleRow, read_csv

import numpy as np

R = ("direction", "position")
N = 8
PROMPTS = {0: ("a person walks forward", "locomotion", False, False),
           1: ("a person waves with the right hand", "upper-body", False, False),
           2: ("a person squats down", "squat/bend", False, True),
           3: ("a person lies down on the floor", "other", True, False),
           4: ("a person jumps up", "ballistic", False, False)}


def row(pid, s, r, upright, gate, e, source="generated", error="", caption=None):
    cap, cat, excluded, low = PROMPTS.get(pid, ("a person walks", "locomotion", False, False))
    nan = math.nan
    return SampleRow(
        prompt_id=pid, caption=caption or cap, category=cat, excluded=excluded, low_pelvis=low,
        source=source, sample=s, seed=100 * pid + s, retargeter=r, policy="wbc", error=error,
        gate="" if error else gate, upright=upright, tracked=upright and gate == "PASS",
        tracked_strict=False, gate_strict="" if error else "REJECT", e=nan if error else e,
        min_pelvis_height=nan if error else (0.7 if upright else 0.1),
        max_tilt=nan if error else (0.1 if upright else 1.5), base_error_max=nan,
        k_trunk_lean=nan if error else 0.1 * (7 - s), k_pelvis_excursion=nan if error else 0.5,
        k_min_pelvis_height=nan if error else 0.7,
        k_flight_fraction=nan if error else (0.0 if upright else 1.0),
        k_peak_joint_rate=nan if error else 5.0, k_start_deviation=nan if error else 0.2)


def table() -> list[SampleRow]:
    rows = []
    for s in range(N):
        rows.append(row(0, s, "direction", s > 0, "PASS" if s == 5 else
                        ("CAUTION" if s > 0 else "REJECT"), 0.15))
        rows.append(row(0, s, "position", False, "REJECT", 0.3))
        rows.append(row(1, s, "direction", False, "REJECT", 0.3))
        rows.append(row(1, s, "position", s == 3, "PASS" if s == 3 else "REJECT", 0.1))
        rows.append(row(2, s, "direction", True, "PASS", 0.100 + s / 1000))
        rows.append(row(2, s, "position", True, "PASS", 0.200 + s / 1000))
        for r in R:
            rows.append(row(3, s, r, False, "REJECT", 0.4))
            rows.append(row(4, s, r, False, "REJECT", 0.4,
                            error="rollout diverged" if (s, r) == (7, "position") else ""))
    rows.append(row(10, 0, "direction", True, "PASS", 0.12, source="real"))
    rows.append(row(10, 0, "position", False, "REJECT", 0.3, source="real"))
    return rows


# P2's direction samples get closer to the prompt the later they are; nothing else differs.
DISTANCES = SemanticDistances(
    distances={("generated", 2, s, "direction"): 1.0 - 0.1 * s for s in range(N)}
    | {("generated", 2, s, "position"): 0.5 for s in range(N)},
    kind="matching", unit="match")


def generated():
    prompts = [p for p in group_prompts(table()) if p.source == "generated"]
    return evaluate_source("generated", prompts, R, DISTANCES)


def upright(ev, pool, arm):
    r = ev.summaries[pool][arm].upright
    return (r.k, r.n)


def test_the_arms_by_hand():
    ev = generated()
    assert len(ev.prompts) == 4 and [p.prompt_id for p in ev.excluded] == [3]
    assert ev.num_samples == N
    expected = {  # (single, kinematic, physics, oracle) upright of 4 prompts
        "direction": (1, 2, 2, 2), "position": (1, 2, 2, 2), UNION: (1, 3, 3, 3)}
    for pool, counts in expected.items():
        got = tuple(upright(ev, pool, a)[0] for a in ("single", "kinematic", "physics", "oracle"))
        assert got == counts, pool
        assert all(upright(ev, pool, a)[1] == 4 for a in ("single", "physics", "oracle"))
    # The chosen clips' gates: direction physics = P0 sample 5 PASS, P2 PASS; P1 and P4 none.
    assert ev.summaries["direction"]["physics"].gates == (2, 0, 0, 2)
    # The single sample executes whatever sample 0 did: P0, P1, P4 REJECT, P2 PASS.
    assert ev.summaries["direction"]["single"].gates == (1, 0, 3, 0)
    assert ev.summaries["direction"]["physics"].mean_e == pytest.approx((0.15 + 0.100) / 2)
    # Kinematic: flight fraction singles out the falls, then the lowest trunk lean (sample 7).
    p0 = next(c for c in ev.choices[UNION] if c.prompt.prompt_id == 0)
    assert p0.chosen["kinematic"].key == (7, "direction")
    assert p0.chosen["physics"].key == (5, "direction")
    # Tracked (here: upright and PASS) of the union's physics choice: P0 s5, P1 s3, P2 s0.
    assert ev.summaries[UNION]["physics"].tracked.k == 3
    assert ev.summaries[UNION]["oracle"].gates is None


def test_the_semantic_arm_changes_only_the_near_tie():
    ev = generated()
    changed = {pool: [c.prompt.prompt_id for c in cs
                      if c.chosen["physics"].__class__ is not type(None)
                      and c.chosen["semantic"] is not None
                      and c.chosen["physics"].key != c.chosen["semantic"].key]
               for pool, cs in ev.choices.items()}
    assert changed == {"direction": [2], "position": [], UNION: [2]}
    p2 = next(c for c in ev.choices[UNION] if c.prompt.prompt_id == 2)
    # Within 0.02 rad of e = 0.100: every direction sample (0.100..0.107), no position one.
    assert p2.chosen["physics"].key == (0, "direction")
    assert p2.chosen["semantic"].key == (7, "direction")
    assert upright(ev, UNION, "semantic") == upright(ev, UNION, "physics")


def test_the_curve_runs_from_the_single_sample_to_the_physics_best():
    prompts = generated().prompts
    rows = [r for p in prompts for r in p.rows]
    norm = fitted_normalizer(rows)
    ev = generated()
    for pool in R:
        curve = best_of_n_curve(prompts, pool, R, norm, N)
        assert [p.n for p in curve] == list(range(1, N + 1))
        assert curve[0].physics_upright == ev.summaries[pool]["single"].upright
        assert curve[-1].physics_upright == ev.summaries[pool]["physics"].upright
        assert curve[-1].gap_to_ceiling == 0.0
    direction = best_of_n_curve(prompts, "direction", R, norm, N)
    assert [p.physics_upright.k for p in direction] == [1, 2, 2, 2, 2, 2, 2, 2]
    # P0's only PASS is sample 5: it joins P2 from n = 6 on.
    assert [p.physics_pass.k for p in direction] == [1, 1, 1, 1, 1, 2, 2, 2]
    assert direction[0].gap_to_ceiling == pytest.approx(0.25)
    with pytest.raises(ValueError, match="max_n"):
        best_of_n_curve(prompts, "direction", R, norm, 0)


def test_union_ceiling_and_low_pelvis_split():
    ev = generated()
    any_upright = {pool: sum(c.oracle_upright for c in cs) for pool, cs in ev.choices.items()}
    assert any_upright == {"direction": 2, "position": 2, UNION: 3}
    low = [c for c in ev.choices[UNION] if c.prompt.low_pelvis]
    assert [c.prompt.prompt_id for c in low] == [2]
    assert summarize(low, "single").upright.k == 1


def test_fall_auroc_of_a_perfect_feature_and_the_combined_score():
    ev = generated()
    by_name = {a.name: a for a in fall_aurocs(ev.rows, ev.normalizer)}
    assert by_name["flight_fraction"].auroc == 1.0
    assert by_name[COMBINED].auroc > 0.5
    assert by_name["trunk_lean"].num_samples == 4 * N * 2 - 1  # P4's failed rollout left out
    assert math.isnan(by_name["peak_joint_rate"].auroc) is False  # constant: 0.5
    assert by_name["peak_joint_rate"].auroc == 0.5


def test_the_report_files(tmp_path):
    path = write_report(table(), tmp_path / "report", None, semantic=DISTANCES)
    assert path == tmp_path / "report" / "report.md" and path.is_file()
    text = path.read_text()
    for name in ("best_of_n.png", "upright_by_category.png", "best_of_n_real.png",
                 "upright_by_category_real.png"):
        assert (path.parent / name).stat().st_size > 10_000, name
        assert f"]({name})" in text
    assert len(read_csv(path.parent / "samples.csv")) == len(table())
    assert "4 prompts in the rates, 1 excluded" in text
    assert '"a person lies down on the floor"' in text
    # The union's physics arm: 3 of 4 upright; the real control's: 1 of 1.
    assert "| generated | union | physics best-of-N (S3, paper criterion) | 0.750 [" in text
    assert "| real | union | physics best-of-N (S3, paper criterion) | 1.000 [" in text
    assert "| generated | direction | 1/4 |" in text  # the semantic arm changed P2
    assert "semantic-aware best-of-N" in text


def test_without_a_cache_the_semantic_arm_is_skipped_and_says_why(tmp_path):
    assert not semantic_distances(table(), {}, "no cache").available
    text = write_report(table(), tmp_path, None).read_text()
    assert "Skipped: no per-sample cache was given" in text
    assert "semantic-aware best-of-N" not in text.split("## Semantic")[0]
    with pytest.raises(ValueError, match="empty"):
        write_report([], tmp_path, None)


def test_executed_distance_after_root_alignment():
    rng = np.random.default_rng(3)
    pose, velocity = rng.normal(size=(22, 3)), rng.normal(size=(22, 3))

    def motion(t):  # linear in time, so resampling it is exact
        return pose + velocity * np.asarray(t)[:, None, None]

    gen = motion(np.arange(20) / 20.0)
    # The same motion 1 m aside, at 50 fps after a 1 s blend (held still): distance 0.
    t = np.arange(110) / 50.0
    exe = motion(np.maximum(t - 1.0, 0.0)) + np.array([1.0, 0.0, 0.0])
    assert executed_distance(gen, 20.0, exe, 50.0, clip_start=1.0) == pytest.approx(0.0, abs=1e-9)
    # The G1's size does not count: the same motion at 0.78 of the size is at distance 0.
    assert executed_distance(gen, 20.0, 0.78 * exe, 50.0, clip_start=1.0) == pytest.approx(
        0.0, abs=1e-9)
    # Mirrored left-right (bone lengths kept): each joint 2 |y| off its pelvis-relative place.
    mirrored = exe * np.array([1.0, -1.0, 1.0])
    by_hand = np.mean(2 * np.abs(gen[:, :, 1] - gen[:, :1, 1]))
    assert executed_distance(gen, 20.0, mirrored, 50.0, clip_start=1.0) == pytest.approx(by_hand)
    # A rollout that stopped before the clip began covers nothing.
    assert math.isnan(executed_distance(gen, 20.0, exe[:10], 50.0, clip_start=1.0))
    with pytest.raises(ValueError, match="expected"):
        executed_distance(gen[:, :21], 20.0, exe, 50.0)


# -- the semantic arm from a per-sample cache ---------------------------------------------------

def _stance_qpos(g1, frames: int, elbow: float = 0.0) -> np.ndarray:
    from s3 import g1_spec
    q = np.zeros((frames, 36))
    q[:, 2] = g1.nominal_pelvis_height
    q[:, 3] = 1.0
    q[:, 7:] = g1_spec.DEFAULT_STANCE
    for side in ("left", "right"):
        q[:, 7 + g1_spec.JOINT_NAMES.index(f"{side}_elbow_joint")] += elbow
    return q


def _cached_prompt(g1, tmp_path):
    """Prompt 2 of the table: its direction samples 0 and 1 stood at the stance and with
    bent elbows; the generated motion is the bent-elbow one (sample 1's executed clip)."""
    from s3.g1_joints22 import qpos_to_joints22
    from s3_eval.executed import clip_frames
    from s3_eval.table import CachedSample, save_sample
    rows = {(r.prompt_id, r.sample, r.retargeter): r for r in table()}
    span = clip_frames(20, 50.0)
    total = span.stop + 101
    bent = _stance_qpos(g1, total, elbow=-0.8)
    generated = qpos_to_joints22(g1, bent[span], 50.0)
    assert generated.shape == (20, 22, 3)
    for s, elbow in ((0, 0.0), (1, -0.8)):
        save_sample(tmp_path, CachedSample(rows[(2, s, "direction")], generated,
                                           _stance_qpos(g1, total), _stance_qpos(g1, total, elbow),
                                           50.0))
    return tmp_path


def test_the_fallback_distance_prefers_the_executed_clip_that_did_what_was_generated(g1,
                                                                                      tmp_path):
    from s3_eval.semantic import load_cache
    samples, why = load_cache(_cached_prompt(g1, tmp_path))
    assert why == "" and len(samples) == 2
    sem = semantic_distances(table(), samples, files=tmp_path / "no_evaluator", g1=g1)
    assert sem.available and sem.kind == "fidelity" and sem.unit == "m"
    assert "files absent" in sem.evaluator_skipped
    d0, d1 = sem.distances[("generated", 2, 0, "direction")], sem.distances[("generated", 2, 1,
                                                                               "direction")]
    assert d1 == pytest.approx(0.0, abs=1e-9) and d0 > 0.01  # two wrists of 22 joints moved
    # Sample 1 (e 0.101) is within 0.02 rad of sample 0 (e 0.100): the semantic arm takes it.
    ev = evaluate_source("generated", [p for p in group_prompts(table())
                                       if p.source == "generated"], R, sem)
    p2 = next(c for c in ev.choices["direction"] if c.prompt.prompt_id == 2)
    assert (p2.chosen["physics"].candidate_index, p2.chosen["semantic"].candidate_index) == (0, 1)


def test_with_evaluator_files_the_distance_is_the_matching_distance(g1, tmp_path):
    from s3.t2m_random_files import write_random_evaluator_files
    from s3_eval.semantic import load_cache
    files = write_random_evaluator_files(tmp_path / "t2m", seed=0)
    samples, _ = load_cache(_cached_prompt(g1, tmp_path / "cache"))
    sem = semantic_distances(table(), samples, files=files, g1=g1)
    assert sem.kind == "matching" and len(sem.distances) == 2
    assert all(math.isfinite(d) and d > 0 for d in sem.distances.values())
    out = write_report(table(), tmp_path / "report", tmp_path / "cache", evaluator_files=files)
    text = out.read_text()
    assert "matching distance between the caption and the executed clip" in text
    assert "| executed | 1 |" in text  # one prompt has a cached physics choice


def test_one_retargeter_has_no_union_pool(tmp_path):
    rows = [r for r in table() if r.retargeter == "direction"]
    text = write_report(rows, tmp_path, None).read_text()
    assert "| union |" not in text and "any retargeter (union)" not in text
    assert "| generated | direction | physics best-of-N (S3, paper criterion) | 0.500 [" in text


def test_the_strict_arm_executes_what_criterion_strict_would():
    # Only P2's direction sample 6 keeps its base within the strict bounds: the strict arm
    # executes it where the paper's physics arm keeps the lowest e (sample 0); elsewhere every
    # sample is strict REJECT, so it executes nothing.
    from dataclasses import replace
    rows = [replace(r, tracked_strict=True, gate_strict="PASS")
            if (r.prompt_id, r.sample, r.retargeter, r.source) == (2, 6, "direction", "generated")
            else r for r in table()]
    prompts = [p for p in group_prompts(rows) if p.source == "generated"]
    ev = evaluate_source("generated", prompts, R, DISTANCES)
    p2 = next(c for c in ev.choices[UNION] if c.prompt.prompt_id == 2)
    assert p2.chosen["physics"].key == (0, "direction")
    assert p2.chosen["strict"].key == (6, "direction")
    strict = ev.summaries[UNION]["strict"]
    assert (strict.tracked_strict.k, strict.tracked_strict.n) == (1, 4)
    assert strict.gates == (1, 0, 0, 3)
    assert ev.summaries[UNION]["oracle"].tracked_strict.k == 1
    assert ev.summaries[UNION]["physics"].tracked_strict.k == 0
