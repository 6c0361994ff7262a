"""Captions as the T2M text encoder reads them (s3.t2m_text): stored tokens, GloVe files, tagger."""

import pickle

import numpy as np
import pytest

from s3.t2m_random_files import TEST_WORDS, write_random_evaluator_files
from s3.t2m_text import (MAX_TEXT_LEN, POS_CATEGORIES, VIP_WORDS, Caption, TextFileError,
                         WordVectorizer, glove_files, lemmatize, parse_caption_line,
                         parse_tokens, read_captions, tag_caption)


@pytest.fixture(scope="module")
def words(tmp_path_factory) -> WordVectorizer:
    root = tmp_path_factory.mktemp("glove_only")
    write_random_evaluator_files(root, seed=1, checkpoint=False)
    return WordVectorizer.from_folder(root / "glove")


def test_official_categories_and_vip_lists():
    assert len(POS_CATEGORIES) == 15
    assert POS_CATEGORIES[0] == "VERB" and POS_CATEGORIES[9] == "Loc_VIP"
    assert POS_CATEGORIES[-1] == "OTHER"
    assert "counterclockwise" in VIP_WORDS["Loc_VIP"] and "feet" in VIP_WORDS["Body_VIP"]
    assert "handrail" in VIP_WORDS["Obj_VIP"] and "climb" in VIP_WORDS["Act_VIP"]
    assert "angrily" in VIP_WORDS["Desc_VIP"]


def test_humanml3d_lines_parse_with_their_stored_tokens(tmp_path):
    line = ("a man kicks something with his left leg.#a/DET man/NOUN kick/VERB "
            "something/PRON with/ADP his/DET left/ADJ leg/NOUN#0.0#0.0")
    cap = parse_caption_line(line)
    assert cap.text == "a man kicks something with his left leg."
    assert cap.tokens[2] == ("kick", "VERB") and len(cap.tokens) == 8
    assert (cap.start, cap.end) == (0.0, 0.0)
    f = tmp_path / "000001.txt"
    f.write_text(line + "\nsomeone waves#someone/PRON wave/VERB#1.5#4.0\n", encoding="utf-8")
    caps = read_captions(f)
    assert caps[1] == Caption("someone waves", (("someone", "PRON"), ("wave", "VERB")), 1.5, 4.0)


def test_bad_lines_are_named(tmp_path):
    with pytest.raises(TextFileError, match="word/POS"):
        parse_tokens("a/DET man")
    with pytest.raises(TextFileError, match="caption#tokens"):
        parse_caption_line("no tokens here")
    f = tmp_path / "bad.txt"
    f.write_text("ok#ok/ADJ#0#0\nbroken#x#0#0\n")
    with pytest.raises(TextFileError, match="bad.txt"):
        read_captions(f)


def test_encode_pads_and_marks_like_the_official_dataset(words):
    enc = words.encode((("a", "DET"), ("person", "NOUN"), ("walk", "VERB")))
    assert enc.word_vectors.shape == (MAX_TEXT_LEN + 2, 300)
    assert enc.pos_onehot.shape == (MAX_TEXT_LEN + 2, 15)
    assert enc.length == 5                                   # sos a person walk eos
    np.testing.assert_array_equal(enc.word_vectors[0], words.vectors[words.index["sos"]])
    np.testing.assert_array_equal(enc.word_vectors[4], words.vectors[words.index["eos"]])
    np.testing.assert_array_equal(enc.word_vectors[5:], np.broadcast_to(
        words.vectors[words.index["unk"]], (MAX_TEXT_LEN - 3, 300)))
    other = POS_CATEGORIES.index("OTHER")
    assert enc.pos_onehot[[0, 4, 5, 21], other].tolist() == [1, 1, 1, 1]
    assert enc.pos_onehot[1, POS_CATEGORIES.index("DET")] == 1
    assert enc.pos_onehot[3, POS_CATEGORIES.index("Act_VIP")] == 1      # walk: VIP override
    np.testing.assert_array_equal(enc.pos_onehot.sum(axis=1), np.ones(22))


def test_long_captions_are_cut_to_twenty_tokens(words):
    enc = words.encode([("walk", "VERB")] * 30)
    assert enc.length == MAX_TEXT_LEN + 2
    np.testing.assert_array_equal(enc.word_vectors[-1], words.vectors[words.index["eos"]])


def test_unknown_words_are_unk_and_other(words):
    vec, onehot = words.token_inputs("zyzzyva", "NOUN")
    np.testing.assert_array_equal(vec, words.vectors[words.index["unk"]])
    assert onehot[POS_CATEGORIES.index("OTHER")] == 1 and onehot.sum() == 1
    _, onehot = words.token_inputs("person", "PROPN")        # a tag outside the 15: OTHER
    assert onehot[POS_CATEGORIES.index("OTHER")] == 1
    _, onehot = words.token_inputs("left", "ADJ")            # VIP beats the tagger
    assert onehot[POS_CATEGORIES.index("Loc_VIP")] == 1


def test_glove_files_that_are_not_plain_data_are_refused(tmp_path, words):
    data, words_path, idx_path = glove_files(tmp_path)
    np.save(data, words.vectors)
    with words_path.open("wb") as f:
        pickle.dump(list(words.index), f)
    with idx_path.open("wb") as f:
        pickle.dump({"sos": np.int64(0)}, f)                  # names a numpy class
    with pytest.raises(TextFileError, match="only plain lists"):
        WordVectorizer.from_folder(tmp_path)
    idx_path.unlink()
    with pytest.raises(TextFileError, match="lacks our_vab_idx.pkl"):
        WordVectorizer.from_folder(tmp_path)
    with pytest.raises(TextFileError, match=r"\(V, 300\)"):
        WordVectorizer(np.zeros((3, 50)), {"sos": 0, "eos": 1, "unk": 2})
    with pytest.raises(TextFileError, match="'unk'"):
        WordVectorizer(np.zeros((3, 300)), {"sos": 0, "eos": 1})


@pytest.mark.parametrize("caption, tokens", [
    ("A person walks forward.", "a/DET person/NOUN walk/VERB forward/ADV"),
    ("a man kicks with his left leg", "a/DET man/NOUN kick/VERB with/ADP his/DET left/ADJ leg/NOUN"),
    ("the person raises both arms over the head",
     "the/DET person/NOUN raise/VERB both/DET arm/NOUN over/ADP the/DET head/NOUN"),
    ("someone is walking in a circle", "someone/PRON is/AUX walk/VERB in/ADP a/DET circle/NOUN"),
    ("a person turns counter-clockwise", "a/DET person/NOUN turn/VERB counterclockwise/ADV"),
    ("a person steps to the right side",
     "a/DET person/NOUN step/VERB to/ADP the/DET right/ADJ side/NOUN"),
    ("someone bends over to pick up a ball",
     "someone/PRON bend/VERB over/ADP to/OTHER pick/VERB up/ADP a/DET ball/NOUN"),
])
def test_fallback_tagger_on_typical_captions(words, caption, tokens):
    assert tag_caption(caption, words) == parse_tokens(tokens)


def test_lemmas_follow_the_pipeline_rules(words):
    assert lemmatize("stepped", "VERB") == "step"
    assert lemmatize("running", "VERB") == "run"
    assert lemmatize("feet", "NOUN") == "foot"
    assert lemmatize("toes", "NOUN") == "toe" and lemmatize("reaches", "VERB") == "reach"
    assert lemmatize("left", "VERB") == "left"               # the pipeline's exception
    assert lemmatize("walks", "ADJ") == "walks"              # only NOUN and VERB change
    # With a vocabulary, the first candidate it holds: "kicks" -> "kick".
    assert lemmatize("kicks", "VERB", words) == "kick"
    assert "kicks" in TEST_WORDS                             # even though "kicks" is a word
