"""Captions as the T2M text encoder reads them: ``word/POS`` tokens, GloVe vectors, POS one-hots.

Facts of the official pipeline (text-to-motion ``utils/word_vectorizer.py`` and
``data/dataset.py``, HumanML3D ``text_process.py``; research/momask.md 3.3):

* HumanML3D's ``texts/<id>.txt`` lines are ``caption#tokens#start#end``; tokens are
  ``word/POS`` from spaCy ``en_core_web_sm``: ``-`` removed, non-alphabetic tokens dropped,
  NOUN and VERB tokens lemmatised except the word "left".
* The encoder reads ``sos/OTHER``, at most ``MAX_TEXT_LEN`` tokens, ``eos/OTHER``, padded with
  ``unk/OTHER`` to ``MAX_TEXT_LEN + 2``; the caption length counts sos and eos.
* A word in the vocabulary gets its GloVe vector (300-d) and the one-hot of its POS among
  ``POS_CATEGORIES``, where the word lists of ``VIP_WORDS`` override the tagger's POS and any
  other tag counts as OTHER. A word outside the vocabulary gets the ``unk`` vector and OTHER.

spaCy and its model are not installed here, so captions that come without stored tokens are
tagged by ``tag_caption``, S3's own **fallback tagger**: closed-class word lists (determiners,
prepositions, pronouns, auxiliaries, numbers, conjunctions), suffix rules for adverbs and
adjectives, a short list of motion verbs plus the VIP action list, and word order (a word after a
determiner, adjective or preposition is a noun; the first open word after a subject is a verb).
Lemmas come from suffix stripping checked against the vocabulary. It is not spaCy: scores of
free captions use it and are therefore not exactly the official evaluator's (the VIP override,
which covers the words that matter most for motion, is exact either way). Measured on 50
motion captions of S3's own against spaCy 3.8's ``en_core_web_sm`` (run outside S3): 359 of
373 tokens reach the encoder identically (same vocabulary word, same one-hot), 38 of 50
captions entirely; 7 of the 14 differences are possessives ("his", "their"), DET here as spaCy
2's tag map gives them, PRON in spaCy 3 (which version tagged HumanML3D is not recorded), and 3
are spaCy's own mistakes ("waves" as a noun in "raises the right arm and waves").
"""

from __future__ import annotations

import pickle
import re
from collections.abc import Container, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

POS_CATEGORIES: tuple[str, ...] = (
    "VERB", "NOUN", "DET", "ADP", "NUM", "AUX", "PRON", "ADJ", "ADV",
    "Loc_VIP", "Body_VIP", "Obj_VIP", "Act_VIP", "Desc_VIP", "OTHER")
"""The 15 one-hot positions, in the official order (``POS_enumerator``)."""

VIP_WORDS: dict[str, frozenset[str]] = {
    # The official lists (utils/word_vectorizer.py), checked in this order.
    "Loc_VIP": frozenset((
        "left", "right", "clockwise", "counterclockwise", "anticlockwise", "forward", "back",
        "backward", "up", "down", "straight", "curve")),
    "Body_VIP": frozenset((
        "arm", "chin", "foot", "feet", "face", "hand", "mouth", "leg", "waist", "eye", "knee",
        "shoulder", "thigh")),
    "Obj_VIP": frozenset((
        "stair", "dumbbell", "chair", "window", "floor", "car", "ball", "handrail", "baseball",
        "basketball")),
    "Act_VIP": frozenset((
        "walk", "run", "swing", "pick", "bring", "kick", "put", "squat", "throw", "hop", "dance",
        "jump", "turn", "stumble", "stop", "sit", "lift", "lower", "raise", "wash", "stand",
        "kneel", "stroll", "rub", "bend", "balance", "flap", "jog", "shuffle", "lean", "rotate",
        "spin", "spread", "climb")),
    "Desc_VIP": frozenset((
        "slowly", "carefully", "fast", "careful", "slow", "quickly", "happy", "angry", "sad",
        "happily", "angrily", "sadly")),
}

MAX_TEXT_LEN = 20
"""Tokens of a caption the encoder reads (more are cut), before sos and eos are added."""

WORD_DIM = 300
"""GloVe vector width (``dim_word``)."""

GLOVE_PREFIX = "our_vab"
"""File prefix of the evaluator's vocabulary: ``our_vab_data.npy``, ``_words.pkl``, ``_idx.pkl``."""

Token = tuple[str, str]
"""(word, POS tag), e.g. ("walk", "VERB")."""


class TextFileError(ValueError):
    """A GloVe file or a HumanML3D text line that cannot be used; the message says why."""


# --- HumanML3D text files ----------------------------------------------------------------------

@dataclass(frozen=True)
class Caption:
    """One line of a HumanML3D ``texts/<id>.txt``.

    Attributes:
        text: the caption as written.  tokens: its stored spaCy ``(word, POS)`` tokens.
        start, end: s, the sub-clip it describes (0, 0: the whole clip).
    """

    text: str
    tokens: tuple[Token, ...]
    start: float = 0.0
    end: float = 0.0


def parse_tokens(field: str) -> tuple[Token, ...]:
    """``"a/DET man/NOUN kick/VERB"`` -> (("a", "DET"), ("man", "NOUN"), ("kick", "VERB"))."""
    tokens = []
    for item in field.split():
        word, sep, pos = item.rpartition("/")
        if not sep or not word or not pos:
            raise TextFileError(f"token {item!r} is not word/POS")
        tokens.append((word, pos))
    return tuple(tokens)


def parse_caption_line(line: str) -> Caption:
    """A ``caption#tokens#start#end`` line (start and end optional) -> ``Caption``."""
    parts = line.strip().split("#")
    if len(parts) < 2:
        raise TextFileError(f"not a HumanML3D text line (caption#tokens#start#end): {line!r}")
    times = [float(p) if p.strip() else 0.0 for p in parts[2:4]]
    times += [0.0] * (2 - len(times))
    if not np.isfinite(times).all():
        raise TextFileError(f"start/end are not finite numbers in {line!r}")
    return Caption(parts[0].strip(), parse_tokens(parts[1]), times[0], times[1])


def read_captions(path: str | Path) -> list[Caption]:
    """Every caption of one HumanML3D ``texts/<id>.txt`` file, in file order."""
    path = Path(path)
    lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    try:
        return [parse_caption_line(ln) for ln in lines]
    except TextFileError as exc:
        raise TextFileError(f"{path}: {exc}") from exc


# --- fallback tagger ---------------------------------------------------------------------------

_CLOSED_CLASS: dict[str, frozenset[str]] = {
    "DET": frozenset((
        "a", "an", "the", "this", "that", "these", "those", "his", "her", "their", "its", "my",
        "your", "our", "some", "any", "each", "every", "another", "both", "all", "no", "either",
        "neither", "which", "what", "whose")),
    "ADP": frozenset((
        "in", "on", "at", "with", "from", "by", "of", "over", "under", "into", "onto",
        "across", "through", "towards", "toward", "along", "behind", "before", "after",
        "above", "below", "between", "beside", "near", "for", "about", "against", "around",
        "upon", "without", "within", "like", "during", "until", "past", "via", "among", "off",
        "out", "throughout", "underneath", "beneath", "inside", "outside", "per")),
    "PRON": frozenset((
        "he", "she", "it", "they", "him", "them", "himself", "herself", "itself",
        "themselves", "someone", "something", "somebody", "anyone", "anything", "everyone",
        "everything", "nothing", "who", "whom", "i", "you", "we", "me", "us", "one",
        "myself", "yourself", "ourselves", "hers", "theirs", "mine", "yours")),
    "AUX": frozenset((
        "is", "are", "was", "were", "be", "been", "being", "am", "has", "have", "had",
        "does", "do", "did", "can", "could", "will", "would", "should", "may", "might",
        "must", "shall")),
    "NUM": frozenset((
        "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven",
        "twelve", "twenty", "thirty", "hundred")),
    "OTHER": frozenset((  # spaCy's CCONJ, SCONJ, PART, INTJ, PROPN: all OTHER to the encoder
        "and", "or", "but", "nor", "so", "yet", "while", "as", "if", "because", "than",
        "when", "whilst", "whereas", "though", "although", "to", "not", "whether")),
    "ADV": frozenset((
        "again", "also", "very", "too", "then", "away", "around", "together", "back",
        "backwards", "forwards", "sideways", "almost", "still", "just", "only", "now",
        "here", "there", "once", "upward", "upwards", "downward", "downwards", "inward",
        "outward", "afterwards", "repeatedly", "twice", "quite", "really", "even", "further",
        "forth", "apart", "ahead", "aside", "overhead", "backward", "forward", "up", "down",
        "clockwise", "counterclockwise", "anticlockwise", "straight")),
    "ADJ": frozenset((
        "left", "right", "other", "several", "few", "many", "much", "more", "most", "same",
        "big", "small", "large", "little", "long", "short", "high", "low", "wide", "open",
        "full", "half", "whole", "quick", "slow", "fast", "first", "second", "third", "last",
        "next", "single", "straight", "circular", "upper", "lower",
        "tall", "deep", "heavy", "light", "imaginary", "different")),
}
# Only "one" can be a pronoun or a number; spaCy tags "one" in "one hand" as NUM.
_NUM_BEFORE_NOUN = frozenset(("one",))

_MOTION_VERBS = frozenset((
    "wave", "clap", "step", "move", "hold", "reach", "touch", "grab", "push", "pull", "punch",
    "stretch", "crouch", "skip", "march", "go", "come", "look", "tilt", "shake", "nod", "bow",
    "twist", "cross", "fall", "crawl", "roll", "lie", "get", "take", "make", "do", "start",
    "begin", "continue", "keep", "perform", "pace", "sway", "wipe", "drink", "eat", "play",
    "catch", "toss", "pause", "return", "circle", "extend", "flex", "fold", "lay", "lunge",
    "swim", "fly", "wiggle", "rock", "trip", "dodge", "duck", "slide", "drag", "carry", "drop",
    "place", "set", "use", "open", "close", "point", "salute", "scratch", "sneak", "tiptoe",
    "limp", "hit", "strike", "block", "swat", "stir", "pour", "hug", "kiss", "hop", "leap",
    "bounce", "wobble", "stagger", "mimic", "pretend", "appear", "seem", "try", "attempt",
    "proceed", "head", "face", "prepare", "react", "shrug", "warm", "exercise", "practice",
    "pat", "tap", "jab", "kneel", "rise", "raise", "lower", "bend", "squat")) | \
    VIP_WORDS["Act_VIP"]

_WORD = re.compile(r"[A-Za-z]+|[^A-Za-z\s]+")


def _words(caption: str) -> list[str]:
    """The alphabetic words of ``caption`` as spaCy's pipeline would keep them: ``-`` removed
    first (so "counter-clockwise" is one word), other punctuation and digits dropped; lowercased
    (the evaluator's vocabulary is all lowercase)."""
    return [w.lower() for w in _WORD.findall(caption.replace("-", "")) if w.isalpha()]


def lemma_candidates(word: str, pos: str) -> list[str]:
    """Possible lemmas of a NOUN or VERB ``word``, most specific first (the word itself last)."""
    out = []
    irregular = {"feet": "foot", "men": "man", "women": "woman", "people": "person",
                 "went": "go", "goes": "go", "ran": "run", "sat": "sit", "stood": "stand",
                 "took": "take", "threw": "throw", "thrown": "throw", "bent": "bend",
                 "knelt": "kneel", "fell": "fall", "lay": "lie", "lying": "lie", "held": "hold",
                 "got": "get", "came": "come", "swung": "swing", "spun": "spin",
                 "brought": "bring", "caught": "catch", "made": "make", "did": "do",
                 "done": "do", "began": "begin", "rose": "rise", "leapt": "leap",
                 "hands": "hand", "knees": "knee", "children": "child", "does": "do"}
    if word in irregular:
        out.append(irregular[word])
    for suffix in ("ing", "ed"):
        if pos != "VERB" or not word.endswith(suffix) or len(word) <= len(suffix) + 2:
            continue
        stem = word[:-len(suffix)]
        if len(stem) > 2 and stem[-1] == stem[-2] and stem[-1] not in "lsfz":
            out.append(stem[:-1])                 # running -> run, stepped -> step
        if stem.endswith(("v", "z", "c", "u", "at", "it", "ag", "ar", "os", "is")):
            out.append(stem + "e")                # moving -> move, rotated -> rotate
        if suffix == "ed" and stem.endswith("i"):
            out.append(stem[:-1] + "y")           # carried -> carry
        if suffix == "ing" and stem.endswith("y"):
            out.append(stem[:-1] + "ie")          # lying -> lie
        out += [stem, stem + "e"]
    if word.endswith("ies") and len(word) > 4:
        out.append(word[:-3] + "y")
    if word.endswith(("ses", "xes", "zes", "ches", "shes")) and len(word) > 4:
        out.append(word[:-2])                     # reaches -> reach (toes -> toe below)
    if word.endswith("s") and not word.endswith("ss") and len(word) > 2:
        out.append(word[:-1])
    out.append(word)
    return out


def lemmatize(word: str, pos: str, vocabulary: Container[str] | None = None) -> str:
    """The lemma of ``word`` as the pipeline stores it: NOUN and VERB words (not "left") become
    the first candidate in ``vocabulary`` (without one: the first candidate); others unchanged."""
    if pos not in ("NOUN", "VERB") or word == "left":
        return word
    candidates = lemma_candidates(word, pos)
    if vocabulary is None:
        return candidates[0]
    return next((c for c in candidates if c in vocabulary), word)


def _closed_class(word: str) -> str | None:
    for pos, words in _CLOSED_CLASS.items():
        if word in words:
            return pos
    return None


def _looks_like_verb(word: str) -> bool:
    if word in _MOTION_VERBS:
        return True
    return any(c in _MOTION_VERBS for c in lemma_candidates(word, "VERB")[:-1])


def tag_caption(caption: str, vocabulary: Container[str] | None = None) -> tuple[Token, ...]:
    """S3's fallback tagger (see the module doc): ``(word, POS)`` tokens of a free caption, with
    NOUN and VERB words lemmatised against ``vocabulary`` (the GloVe word list)."""
    words = _words(caption)
    tags: list[str] = []
    for i, word in enumerate(words):
        prev = tags[-1] if tags else ""
        nxt = words[i + 1] if i + 1 < len(words) else ""
        closed = _closed_class(word)
        if word in _NUM_BEFORE_NOUN and nxt and _closed_class(nxt) is None \
                and not _looks_like_verb(nxt):
            tags.append("NUM")
        elif word in ("left", "right") and prev in ("DET", "ADJ") and nxt \
                and _closed_class(nxt) is None:
            tags.append("ADJ")                    # "his left arm"
        elif word in ("up", "down", "out", "off", "over"):
            tags.append("ADP")                    # particles: spaCy's ADP ("sits down")
        elif word == "to":                        # "to the left": ADP; "to pick": PART
            tags.append("OTHER" if nxt and _closed_class(nxt) is None and _looks_like_verb(nxt)
                        else "ADP")
        elif closed is not None:
            tags.append(closed)
        elif word.endswith("ly") and len(word) > 4:
            tags.append("ADV")
        elif prev in ("DET", "ADJ", "ADP", "NUM") and not (
                prev == "ADP" and words[i - 1] == "to" and _looks_like_verb(word)):
            # A verb after an adjective ("slowly walks" is ADV) is rare in captions.
            tags.append("ADJ" if word.endswith(("ward", "ful", "ous", "al", "ive"))
                        and nxt and _closed_class(nxt) is None else "NOUN")
        elif _looks_like_verb(word) or prev in ("PRON", "AUX", "OTHER") or (
                prev == "NOUN" and word.endswith("s")):
            tags.append("VERB")
        else:
            tags.append("NOUN")
    return tuple((lemmatize(w, p, vocabulary), p) for w, p in zip(words, tags))


# --- GloVe vocabulary and the encoder's inputs -------------------------------------------------

class _PlainUnpickler(pickle.Unpickler):
    """Unpickles lists, dicts, strings and numbers only: refuses every class or function, so a
    vocabulary file cannot run code (the official pickles hold a list and a dict)."""

    def find_class(self, module: str, name: str):  # noqa: D102
        raise TextFileError(f"vocabulary pickle names {module}.{name}; only plain lists and "
                            "dicts of words are accepted")


def _load_plain_pickle(path: Path) -> object:
    try:
        with path.open("rb") as f:
            return _PlainUnpickler(f).load()
    except TextFileError as exc:
        raise TextFileError(f"{path}: {exc}") from exc
    except Exception as exc:
        raise TextFileError(f"cannot read {path}: {exc}") from exc


def glove_files(folder: str | Path, prefix: str = GLOVE_PREFIX) -> tuple[Path, Path, Path]:
    """(vectors .npy, words .pkl, word -> index .pkl) paths in a GloVe folder."""
    folder = Path(folder)
    return (folder / f"{prefix}_data.npy", folder / f"{prefix}_words.pkl",
            folder / f"{prefix}_idx.pkl")


@dataclass(frozen=True)
class EncodedCaption:
    """The text encoder's inputs for one caption.

    Attributes:
        word_vectors: (MAX_TEXT_LEN + 2, 300) GloVe vectors (sos, tokens, eos, unk padding).
        pos_onehot: (MAX_TEXT_LEN + 2, 15) one-hot over ``POS_CATEGORIES``.
        length: tokens the encoder reads, sos and eos included (2 .. MAX_TEXT_LEN + 2).
    """

    word_vectors: np.ndarray
    pos_onehot: np.ndarray
    length: int


class WordVectorizer:
    """The evaluator's vocabulary: GloVe vectors of ``our_vab_words.pkl`` (official format).

    Attributes:
        vectors: (V, 300) float32 rows; ``index``: word -> row.
    """

    def __init__(self, vectors: np.ndarray, index: dict[str, int]) -> None:
        v = np.asarray(vectors, dtype=np.float32)
        if v.ndim != 2 or v.shape[1] != WORD_DIM:
            raise TextFileError(f"GloVe vectors must be (V, {WORD_DIM}), got shape {v.shape}")
        for word in ("sos", "eos", "unk"):
            if word not in index:
                raise TextFileError(f"the vocabulary lacks {word!r} (the encoder's markers)")
        bad = [w for w, i in index.items() if not 0 <= int(i) < v.shape[0]]
        if bad:
            raise TextFileError(f"vocabulary index of {bad[0]!r} is outside the {v.shape[0]} "
                                "vectors")
        self.vectors = v
        self.index = {str(w): int(i) for w, i in index.items()}

    @classmethod
    def from_folder(cls, folder: str | Path, prefix: str = GLOVE_PREFIX) -> WordVectorizer:
        """Load ``<prefix>_data.npy``, ``_words.pkl`` and ``_idx.pkl`` from ``folder``."""
        data, words_path, idx_path = glove_files(folder, prefix)
        missing = [p.name for p in (data, words_path, idx_path) if not p.is_file()]
        if missing:
            raise TextFileError(f"GloVe folder {folder} lacks {', '.join(missing)}")
        words = _load_plain_pickle(words_path)
        idx = _load_plain_pickle(idx_path)
        if not isinstance(words, list) or not isinstance(idx, dict):
            raise TextFileError(f"{words_path.name} must hold a list and {idx_path.name} a "
                                f"dict, got {type(words).__name__} and {type(idx).__name__}")
        vectors = np.load(data, allow_pickle=False)
        # The official loader keeps the words of the list, each at its index.
        missing_idx = [w for w in words if w not in idx]
        if missing_idx:
            raise TextFileError(f"{idx_path.name} has no index for {missing_idx[0]!r}")
        return cls(vectors, {w: idx[w] for w in words})

    def __contains__(self, word: object) -> bool:
        return word in self.index

    def __len__(self) -> int:
        return len(self.index)

    def token_inputs(self, word: str, pos: str) -> tuple[np.ndarray, np.ndarray]:
        """((300,) vector, (15,) one-hot) of one token, by the official rules."""
        onehot = np.zeros(len(POS_CATEGORIES), dtype=np.float32)
        if word not in self.index:
            onehot[POS_CATEGORIES.index("OTHER")] = 1.0
            return self.vectors[self.index["unk"]], onehot
        tag = next((k for k, words in VIP_WORDS.items() if word in words), pos)
        onehot[POS_CATEGORIES.index(tag if tag in POS_CATEGORIES else "OTHER")] = 1.0
        return self.vectors[self.index[word]], onehot

    def encode(self, tokens: Sequence[Token]) -> EncodedCaption:
        """The encoder's inputs of ``tokens``: sos, the first ``MAX_TEXT_LEN``, eos, unk pad."""
        body = [(w, p) for w, p in tokens][:MAX_TEXT_LEN]
        seq = [("sos", "OTHER"), *body, ("eos", "OTHER")]
        length = len(seq)
        seq += [("unk", "OTHER")] * (MAX_TEXT_LEN + 2 - length)
        vecs, onehots = zip(*(self.token_inputs(w, p) for w, p in seq))
        return EncodedCaption(np.stack(vecs), np.stack(onehots), length)
