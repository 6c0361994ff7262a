"""Caption rules (category, exclusion, low pelvis), prompt readers and the stratified draw."""

from pathlib import Path

import pytest

from s3.errors import S3Error
from s3_eval.captions import (CATEGORIES, category, exclusion_reasons, is_low_pelvis,
                              labelled, parse_counts, parse_humanml3d_line, read_prompts,
                              shortest_caption, stratified_sample)


@pytest.mark.parametrize("caption, expected", [
    ("a person walks forward slowly", "locomotion"),
    ("someone jogs in place", "locomotion"),
    ("a man steps to the left", "locomotion"),
    ("a person turns around to the right", "turning"),
    ("a person walks in a circle", "turning"),          # turning outranks locomotion
    ("a person spins on the spot", "turning"),
    ("a person waves with the right hand", "upper-body"),
    ("someone claps their hands above the head", "upper-body"),
    ("a man punches forward with both fists", "upper-body"),
    ("a person squats down and stands back up", "squat/bend"),
    ("a person walks forward then sits down", "squat/bend"),  # the harder part decides
    ("a person bends over to pick something up", "squat/bend"),
    ("a person jumps forward", "ballistic"),             # ballistic outranks locomotion
    ("a man hops on his left foot", "ballistic"),
    ("someone kicks with the right leg", "ballistic"),
    ("a person stands still", "other"),
])
def test_a_caption_gets_the_first_matching_category(caption, expected):
    assert category(caption) == expected


@pytest.mark.parametrize("caption, reason", [
    ("a person lies down on the floor", "lying"),
    ("a person is lying on their back", "lying"),
    ("a baby crawls forward", "crawling"),
    ("a person rolls over on the ground", "rolling"),
    ("a man trips and falls down", "falling"),
    ("a person does push-ups", "push-ups"),
    ("someone does a pushup", "push-ups"),
    ("a person does a handstand", "handstand"),
])
def test_captions_leaving_the_upright_state_are_excluded(caption, reason):
    assert reason in exclusion_reasons(caption)


@pytest.mark.parametrize("caption", ["a person walks forward", "a person rolls his shoulders",
                                     "a person plays the guitar", "a person sits down"])
def test_upright_captions_are_not_excluded(caption):
    assert exclusion_reasons(caption) == []


@pytest.mark.parametrize("caption, low", [
    ("a person sits down on a chair", True), ("a person squats", True),
    ("a man kneels on one knee", True), ("someone bends forward", True),
    ("a person picks up a box", True), ("a person picks the cup up", True),
    ("a person walks forward", False), ("a person waves", False),
    ("a person jumps up", False),
])
def test_the_low_pelvis_label(caption, low):
    assert is_low_pelvis(caption) is low


def test_a_caption_file_with_comments_and_motion_names(tmp_path):
    path = tmp_path / "p.txt"
    path.write_text("# a comment\n\na person walks forward\n01_02\ta person  jumps up\n")
    prompts = read_prompts(path)
    assert [(p.prompt_id, p.caption, p.motion, p.category) for p in prompts] == [
        (0, "a person walks forward", "", "locomotion"),
        (1, "a person jumps up", "01_02", "ballistic")]


def test_bad_prompt_sources_have_clear_errors(tmp_path):
    with pytest.raises(S3Error, match="prompts not found"):
        read_prompts(tmp_path / "none.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(S3Error, match="no captions"):
        read_prompts(tmp_path / "empty.txt")
    with pytest.raises(S3Error, match="split file not found"):
        read_prompts(tmp_path)  # a folder without test.txt


def test_humanml3d_lines_and_the_shortest_caption_of_three_to_twenty_words(tmp_path):
    assert parse_humanml3d_line("a man walks.#a/DET man/NOUN walk/VERB#0.0#0.0") == (
        "a man walks.", 0.0, 0.0)
    assert parse_humanml3d_line("a man kicks#a/DET#1.5#4.0") == ("a man kicks", 1.5, 4.0)
    lines = ["walks#walk/VERB#0.0#0.0",                               # 1 word: too short
             "a person walks forward slowly#x#0.0#0.0",
             "a man walks#x#0.0#0.0",
             " ".join(["word"] * 21) + "#x#0.0#0.0"]                   # 21 words: too long
    assert shortest_caption(lines) == ("a man walks", 0.0, 0.0)
    root = tmp_path / "HumanML3D"
    (root / "texts").mkdir(parents=True)
    (root / "texts" / "000001.txt").write_text("\n".join(lines) + "\n")
    (root / "texts" / "000002.txt").write_text("hi#x#0#0\n")        # no usable caption
    (root / "texts" / "000003.txt").write_text("a person jumps high#x#0.5#2.0\n")
    (root / "test.txt").write_text("000001\n000002\n000003\n000004\n")
    prompts = read_prompts(root)
    assert [(p.motion, p.caption, p.start_s, p.end_s) for p in prompts] == [
        ("000001", "a man walks", 0.0, 0.0), ("000003", "a person jumps high", 0.5, 2.0)]
    assert read_prompts(root / "texts") == prompts
    (root / "val.txt").write_text("000003\n")
    assert [p.motion for p in read_prompts(root, root / "val.txt")] == ["000003"]


def test_the_stratified_draw_takes_the_counts_seeded_and_skips_excluded():
    captions = [f"a person walks forward {i} steps" for i in range(10)]
    captions += [f"a person jumps {i} times" for i in range(5)]
    captions += ["a person crawls forward then jumps", "a person stands still"]
    prompts = [labelled(i, c) for i, c in enumerate(captions)]
    drawn = stratified_sample(prompts, {"locomotion": 3, "ballistic": 2}, seed=1)
    assert sorted(p.category for p in drawn) == ["ballistic"] * 2 + ["locomotion"] * 3
    assert not any(p.excluded for p in drawn)
    assert drawn == stratified_sample(prompts, {"locomotion": 3, "ballistic": 2}, seed=1)
    assert drawn != stratified_sample(prompts, {"locomotion": 3, "ballistic": 2}, seed=2)
    assert [p.prompt_id for p in drawn] == sorted(p.prompt_id for p in drawn)
    with pytest.raises(S3Error, match="ballistic: 6 prompts asked, 5 available"):
        stratified_sample(prompts, {"ballistic": 6})


def test_sample_counts_parse_and_refuse_unknown_categories():
    assert parse_counts("locomotion=40, turning=2") == {"locomotion": 40, "turning": 2}
    assert set(CATEGORIES) == {"locomotion", "turning", "upper-body", "squat/bend", "ballistic",
                               "other"}
    with pytest.raises(S3Error, match="CATEGORY=COUNT"):
        parse_counts("dancing=3")
    with pytest.raises(S3Error, match="not a whole number"):
        parse_counts("turning=x")


def test_the_benchmark_caption_set_is_stratified_as_its_sections_say():
    section, counts = "", {}
    for line in (Path(__file__).resolve().parents[2] / "benchmarks" / "eval_captions.txt").read_text().splitlines():
        if line.startswith("# -- "):
            section = line.removeprefix("# -- ").removesuffix(" --")
        elif line and not line.startswith("#"):
            assert category(line) == section and not exclusion_reasons(line), line
            counts[section] = counts.get(section, 0) + 1
    assert set(counts) == set(CATEGORIES) and min(counts.values()) >= 40
