"""Prompts of an evaluation: reading them, labelling them by keyword rules, drawing a set.

``RULES`` is the one table of the labels (issue 15, after the S3 paper's protocol):

* ``exclude``: the caption asks for leaving the upright state (lying, crawling, rolling,
  falling, push-ups, handstands); an upright criterion does not apply to it.
* ``low_pelvis``: the caption asks for a low pelvis (sit, squat, kneel, bend, pick up), where
  the pelvis-height part of the fall criterion may be violated by the motion itself.
* ``category``: the behaviour category. A caption gets the FIRST category whose pattern
  matches, in table order, so "jumps forward" is ballistic, "walks in a circle" turning, and
  "walks then sits down" squat/bend (the harder part of a compound caption decides).
  Unmatched captions are ``other``.

Patterns are regular expressions matched case-insensitively against the caption.

Prompts come from a text file (one caption a line, optionally ``MOTION<TAB>caption`` naming
the real motion of the control) or from HumanML3D (its ``texts/`` folder and a split file;
of each motion the shortest caption of 3 to 20 words, the paper's choice). A text line of
HumanML3D is ``caption#token/POS token/POS ...#start#end`` (start, end in s; 0 and 0 for the
whole motion).
"""

from __future__ import annotations

import random
import re
from dataclasses import dataclass
from pathlib import Path

from s3.errors import S3Error

CATEGORIES = ("ballistic", "squat/bend", "turning", "locomotion", "upper-body", "other")
"""In rule order; ``other`` has no rule (nothing else matched)."""


@dataclass(frozen=True)
class Rule:
    label: str      # "exclude", "low_pelvis" or "category"
    value: str      # what the label is set to (a reason, or a category)
    pattern: str    # regular expression, case-insensitive


_W = r"\b"
RULES: tuple[Rule, ...] = (
    # -- leaves the upright state: excluded from the upright criterion --------------------------
    Rule("exclude", "lying", _W + r"(lie|lies|lying|lay|lays|laying|laid)\b"),
    Rule("exclude", "crawling", _W + r"crawl(s|ed|ing)?\b"),
    Rule("exclude", "rolling", _W + r"roll(s|ed|ing)?\b(?!\s+(his|her|their|its|the)?\s*"
                               r"(shoulders?|arms?|wrists?|neck|head|ankles?|hips?)\b)"),
    Rule("exclude", "falling", _W + r"(fall|falls|falling|fell|falls? down|tumbl\w*)\b"),
    Rule("exclude", "push-ups", _W + r"(push|press)[- ]?ups?\b"),
    Rule("exclude", "handstand", _W + r"(handstand|headstand|cartwheel)s?\b"),
    # -- a low pelvis is asked for ------------------------------------------------------------
    Rule("low_pelvis", "sit", _W + r"(sit|sits|sitting|sat)\b"),
    Rule("low_pelvis", "squat", _W + r"(squat\w*|crouch\w*)\b"),
    Rule("low_pelvis", "kneel", _W + r"(kneel\w*|knelt)\b"),
    Rule("low_pelvis", "bend", _W + r"(bend|bends|bending|bent)\b"),
    Rule("low_pelvis", "pick up", _W + r"pick(s|ed|ing)?\b(\s+\w+){0,3}?\s+up\b"),
    # -- behaviour category: the first match, in this order ------------------------------------
    Rule("category", "ballistic", _W + r"(jump\w*|hop\w*|leap\w*|skip\w*|bounc\w*|kick\w*"
                                  r")\b"),
    Rule("category", "squat/bend", _W + r"(squat\w*|crouch\w*|lunge\w*|kneel\w*|knelt|bend|bends|bending"
                                   r"|bent|bow|bows|bowing|sit|sits|sitting|sat|stoop\w*"
                                   r"|pick(s|ed|ing)?\b(\s+\w+){0,3}?\s+up|touch(es)? (his|her|their)"
                                   r" toes)\b"),
    Rule("category", "turning", _W + r"(turn\w*|spin\w*|rotat\w*|pivot\w*|twirl\w*|circle\w*"
                                r"|around|u-turn|curv\w*)\b"),
    Rule("category", "locomotion", _W + r"(walk\w*|run|runs|running|ran|jog\w*|step\w*|march\w*"
                                   r"|stroll\w*|stride\w*|strides|pac(e|es|ing)|limp\w*"
                                   r"|sidestep\w*|shuffl\w*|sneak\w*|tiptoe\w*|moves? (forward|backward|"
                                   r"back|left|right|sideways)|goes|go)\b"),
    Rule("category", "upper-body", _W + r"(wave\w*|waving|arms?|hands?|clap\w*|punch\w*|box\w*"
                                   r"|throw\w*|threw|rais\w*|reach\w*|point\w*|stretch\w*|shak\w*"
                                   r"|drink\w*|eat\w*|salut\w*|conduct\w*|play\w*|lift\w*|swing\w*"
                                   r"|shoulders?|elbows?|wrists?|fists?|head|nod\w*|flex\w*"
                                   r"|scratch\w*|wipe\w*|grab\w*|push\w*|pull\w*|hold\w*|stir\w*)\b"),
)

_COMPILED = tuple((rule, re.compile(rule.pattern, re.IGNORECASE)) for rule in RULES)
assert {r.value for r in RULES if r.label == "category"} == set(CATEGORIES) - {"other"}


def _matches(caption: str, label: str) -> list[str]:
    return [rule.value for rule, rx in _COMPILED if rule.label == label and rx.search(caption)]


def category(caption: str) -> str:
    """The behaviour category of ``caption`` (first matching rule in ``RULES``, else other)."""
    found = _matches(caption, "category")
    return found[0] if found else "other"


def exclusion_reasons(caption: str) -> list[str]:
    """Why ``caption`` leaves the upright state ([] when it does not)."""
    return _matches(caption, "exclude")


def is_excluded(caption: str) -> bool:
    return bool(exclusion_reasons(caption))


def is_low_pelvis(caption: str) -> bool:
    return bool(_matches(caption, "low_pelvis"))


# -- prompts ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Prompt:
    """One caption of an evaluation, labelled.

    motion: name of the real motion of the control (a HumanML3D id, or a file stem), "" if none.
    start_s, end_s: the caption's span of that motion (0, 0: the whole motion).
    """

    prompt_id: int
    caption: str
    category: str
    excluded: bool
    low_pelvis: bool
    motion: str = ""
    start_s: float = 0.0
    end_s: float = 0.0


def labelled(prompt_id: int, caption: str, motion: str = "", start_s: float = 0.0,
             end_s: float = 0.0) -> Prompt:
    caption = " ".join(caption.split())
    return Prompt(prompt_id=prompt_id, caption=caption, category=category(caption),
                  excluded=is_excluded(caption), low_pelvis=is_low_pelvis(caption),
                  motion=motion, start_s=start_s, end_s=end_s)


def read_caption_file(path: str | Path) -> list[Prompt]:
    """Captions one a line (``#`` lines and blank lines skipped); ``MOTION<TAB>caption`` names
    the real motion of a caption."""
    path = Path(path)
    if not path.is_file():
        raise S3Error(f"prompts file not found: {path}")
    prompts = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        motion, _, caption = text.rpartition("\t")
        if not caption.strip():
            raise S3Error(f"{path}:{number}: a line with a motion name but no caption")
        prompts.append(labelled(len(prompts), caption, motion=motion.strip()))
    if not prompts:
        raise S3Error(f"{path}: no captions in it")
    return prompts


MIN_WORDS, MAX_WORDS = 3, 20
"""The paper's caption length window, in words."""


def parse_humanml3d_line(line: str) -> tuple[str, float, float]:
    """(caption, start_s, end_s) of one line of a HumanML3D texts file."""
    parts = line.strip().split("#")
    if len(parts) < 4:
        raise ValueError(f"not a HumanML3D text line (caption#tokens#start#end): {line!r}")
    start, end = float(parts[-2] or 0.0), float(parts[-1] or 0.0)
    caption = "#".join(parts[:-3])
    return caption.strip(), (0.0 if start != start else start), (0.0 if end != end else end)


def shortest_caption(lines: list[str]) -> tuple[str, float, float] | None:
    """The shortest caption (in words, then characters; first on ties) of 3 to 20 words."""
    best = None
    for line in lines:
        if not line.strip():
            continue
        caption, start, end = parse_humanml3d_line(line)
        words = len(caption.split())
        if MIN_WORDS <= words <= MAX_WORDS:
            rank = (words, len(caption))
            if best is None or rank < best[0]:
                best = (rank, (caption, start, end))
    return best[1] if best else None


def read_humanml3d(texts_dir: str | Path, split_file: str | Path) -> list[Prompt]:
    """One prompt per motion id of ``split_file`` with a caption of 3 to 20 words."""
    texts_dir, split_file = Path(texts_dir), Path(split_file)
    if not texts_dir.is_dir():
        raise S3Error(f"HumanML3D texts folder not found: {texts_dir}")
    if not split_file.is_file():
        raise S3Error(f"HumanML3D split file not found: {split_file}")
    prompts = []
    for motion in (s.strip() for s in split_file.read_text().splitlines()):
        if not motion:
            continue
        text = texts_dir / f"{motion}.txt"
        if not text.is_file():
            continue  # the split names motions whose text HumanML3D does not ship
        try:
            chosen = shortest_caption(text.read_text(encoding="utf-8").splitlines())
        except ValueError as exc:
            raise S3Error(f"{text}: {exc}") from exc
        if chosen:
            prompts.append(labelled(len(prompts), chosen[0], motion=motion, start_s=chosen[1],
                                    end_s=chosen[2]))
    if not prompts:
        raise S3Error(f"no captions of {MIN_WORDS} to {MAX_WORDS} words for the motions of "
                      f"{split_file} in {texts_dir}")
    return prompts


def read_prompts(source: str | Path, split: str | Path | None = None) -> list[Prompt]:
    """Prompts from a caption file, or from a HumanML3D folder (the dataset root holding
    ``texts/``, or ``texts/`` itself) with ``split`` (default: ``test.txt`` beside ``texts/``)."""
    source = Path(source)
    if source.is_dir():
        texts = source / "texts" if (source / "texts").is_dir() else source
        split_file = Path(split) if split else texts.parent / "test.txt"
        return read_humanml3d(texts, split_file)
    if split:
        raise S3Error(f"--split is for a HumanML3D folder; {source} is not a folder")
    if not source.exists():
        raise S3Error(f"prompts not found: {source} (a caption file, or HumanML3D's folder)")
    return read_caption_file(source)


# -- the stratified draw -------------------------------------------------------------------------

def parse_counts(text: str) -> dict[str, int]:
    """``locomotion=40,turning=40,...`` -> counts per category."""
    counts: dict[str, int] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in CATEGORIES:
            raise S3Error(f"sample count {item!r}: expected CATEGORY=COUNT with CATEGORY one of "
                          f"{', '.join(CATEGORIES)}")
        try:
            counts[name] = int(value)
        except ValueError:
            raise S3Error(f"sample count {item!r}: {value!r} is not a whole number") from None
        if counts[name] < 0:
            raise S3Error(f"sample count {item!r} is negative")
    return counts


def stratified_sample(prompts: list[Prompt], counts: dict[str, int], seed: int = 0,
                      include_excluded: bool = False) -> list[Prompt]:
    """``counts[c]`` prompts of each category c, drawn without replacement (seeded), in the
    input order. Excluded prompts are not drawn unless ``include_excluded``."""
    pool = [p for p in prompts if include_excluded or not p.excluded]
    rng = random.Random(seed)
    chosen: set[int] = set()
    for name in CATEGORIES:
        want = counts.get(name, 0)
        members = [p.prompt_id for p in pool if p.category == name]
        if want > len(members):
            raise S3Error(f"category {name}: {want} prompts asked, {len(members)} available")
        chosen.update(rng.sample(members, want))
    unknown = set(counts) - set(CATEGORIES)
    if unknown:
        raise S3Error(f"unknown categories {sorted(unknown)}; known: {', '.join(CATEGORIES)}")
    return [p for p in prompts if p.prompt_id in chosen]
