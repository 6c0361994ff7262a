"""From a free English caption to a plan: steps of simultaneous actions with parameters.

Handles the phrasing of real captions: lower/upper case, common typos ("adn", "witn") and near
misspellings (edit distance), fillers ("a person", "the man", "figure seen"), sequencing
("then", "and", "while", "before", "after", commas), sides, directions, counts and speed words.
A clause whose verb is not in the vocabulary maps to the most similar primitive by character
trigram similarity of its words to the primitives' descriptions, or to idle standing; the
action says which (``matched_by``).
"""

from __future__ import annotations

import difflib
import re
from collections import Counter
from dataclasses import dataclass, field

WHOLE_BODY = {"walk", "jog", "run", "step", "sidestep", "stairs", "stop", "turn", "spin", "circle",
              "jump", "hop", "jumping_jacks", "bounce", "skip", "kick", "dance", "balance", "squat",
              "bend", "pick_up", "sit", "kneel", "lunge", "crouch", "idle", "march"}
GESTURES = {"wave", "raise", "reach_up", "clap", "punch", "throw", "golf", "drum", "stretch",
            "hand_to", "arm_circles", "flap", "shake", "pour", "look_around"}
LOCOMOTION = {"walk", "jog", "run", "step", "sidestep", "stairs", "circle", "march", "skip"}

# (regex on the normalized clause, primitive, fixed parameters); the first match wins.
_PATTERNS: list[tuple[str, str, dict]] = [
    (r"\bjumping jacks?\b|\bstar jumps?\b", "jumping_jacks", {}),
    (r"\bgolf\b", "golf", {}),
    (r"\barm circles?\b|\bcircles? (his |her |their |the )?arms?\b|\brotates? (his |her |their |the )?arms?\b|\bwindmill", "arm_circles", {}),
    (r"\bpick(s|ed|ing)? (\w+ )?up\b|\bpicks?\b|\bpicking\b|\blift(s|ed|ing)? (\w+ )?(from|off) the (floor|ground)", "pick_up", {}),
    (r"\bsit(s|ting)? down\b|\bsits?\b|\bsitting\b|\bsat\b", "sit", {}),
    (r"\bstand(s|ing)? up\b|\bgets? up\b|\brises?\b", "sit", {"rising": True}),
    (r"\bkneel|\bknee(l|ls)? down\b|\bon (one|his|her|their) knees?\b", "kneel", {}),
    (r"\blunge", "lunge", {}),
    (r"\bcrouch|\bduck", "crouch", {}),
    (r"\bsquat", "squat", {}),
    (r"\bbend(s|ing)?\b|\bbent\b|\bbow(s|ing)?\b|\btouch(es)? (his |her |their |the )?toes\b", "bend", {}),
    (r"\bhop(s|ping|ped)?\b", "hop", {}),
    (r"\bbalanc|\bon one (leg|foot)\b|\bstands? on (his |her |their |the )?(left|right) (leg|foot)", "balance", {}),
    (r"\bskip", "skip", {}),
    (r"\bjump|\bleap", "jump", {}),
    (r"\bbounc", "bounce", {}),
    (r"\bkick", "kick", {}),
    (r"\bdanc", "dance", {}),
    (r"\bside ?step|\bshuffl|\bstrafe", "sidestep", {}),
    (r"\bstairs?\b|\bsteps? up\b|\bclimb", "stairs", {}),
    (r"\bmarch", "march", {}),
    (r"\bjog", "jog", {}),
    (r"\brun(s|ning)?\b|\bsprint|\bran\b", "run", {}),
    (r"\b(in|a) (circle|curve|arc)\b|\bcircles?\b|\bcurve|\barc\b", "circle", {}),
    (r"\bpac(e|es|ing)\b|\bwalk|\bstroll|\bwander|\bstride", "walk", {}),
    (r"\bsteps?\b|\bstepping\b", "step", {}),
    (r"\bspin|\btwirl|\bpirouette", "spin", {}),
    (r"\bturn|\brotat|\bpivot", "turn", {}),
    (r"\bwav(e|es|ing)\b", "wave", {}),
    (r"\bclap", "clap", {}),
    (r"\bpunch|\bbox(es|ing)?\b|\bjab", "punch", {}),
    (r"\bthrow|\btoss|\bpitch", "throw", {}),
    (r"\bdrum", "drum", {}),
    (r"\bflap", "flap", {}),
    (r"\bpour", "pour", {}),
    (r"\bshak", "shake", {}),
    (r"\blook(s|ing)? around\b|\blooks? (left|right|about|side)|\bscan", "look_around", {}),
    (r"\b(hands?|fingers?|arms?) (to|on|at|over|near|behind|against) (his |her |their |the )?(head|face|mouth|ear|chest|hips?|waist)\b|\b(touch|scratch|rub|cover|tap)(es|s|ing)? (his |her |their |the )?(head|face|mouth|ear|chest|hips?|forehead|nose|chin|stomach)", "hand_to", {}),
    (r"\b(eat|drink|sip)", "hand_to", {"target": "mouth"}),
    (r"\breach(es|ing)? (up|high|above|for the sky)|\breaches? up\b|\breach", "reach_up", {}),
    (r"\bstretch", "stretch", {}),
    (r"\b(rais|lift|hold)(e|es|s|ing|ed)? (\w+ )?(both )?(arms?|hands?)\b|\b(arms?|hands?) (up|raised|in the air|overhead)|\braises?\b|\blifts?\b", "raise", {}),
    (r"\bstops?\b|\bhalts?\b|\bpauses?\b", "stop", {}),
    (r"\bstand(s|ing)?\b|\bidle|\bwait|\bstill\b|\bnothing\b", "idle", {}),
]

_DESCRIPTIONS = {
    "walk": "walk walking walks forward stroll amble wander pace trek go move travel proceed",
    "run": "run running sprint dash race rush chase flee",
    "jog": "jog jogging trot",
    "jump": "jump jumping leap hop spring vault",
    "wave": "wave waving greet hello goodbye salute signal gesture beckon",
    "raise": "raise lift arms hands up elevate hold up celebrate cheer",
    "clap": "clap applaud cheer hands together",
    "punch": "punch box fight strike hit jab attack swing fist",
    "throw": "throw toss pitch cast hurl ball",
    "kick": "kick football soccer strike leg",
    "squat": "squat lower crouch down",
    "bend": "bend bow lean forward fold reach down",
    "pick_up": "pick up grab take collect lift object from floor",
    "sit": "sit seat chair down",
    "dance": "dance dancing groove sway party celebrate move rhythm",
    "stretch": "stretch warm up exercise flex yoga limber",
    "turn": "turn rotate around face pivot",
    "look_around": "look around search scan observe watch peek glance",
    "hand_to": "touch scratch rub face head eat drink phone call",
    "balance": "balance stand one leg flamingo pose",
    "shake": "shake shiver tremble wiggle",
    "drum": "drum play instrument tap beat",
    "golf": "golf swing club bat baseball",
    "idle": "stand still wait idle rest nothing",
}

_TYPOS = {"adn": "and", "nad": "and", "witn": "with", "wiht": "with", "teh": "the", "hsi": "his",
          "th": "the", "ot": "to", "fo": "of", "arond": "around", "aroudn": "around",
          "forwad": "forward", "foward": "forward", "fowards": "forward", "backwads": "backward",
          "wlaks": "walks", "wals": "walks", "walsk": "walks", "rigth": "right", "rigt": "right",
          "lef": "left", "lfet": "left", "jumsp": "jumps", "squats": "squats", "twise": "twice",
          "hiself": "himself", "sideway": "sideways", "clockwize": "clockwise"}
_FILLER = re.compile(
    r"\b(a|an|the|this|that|person|man|woman|human|guy|lady|boy|girl|figure|someone|somebody|"
    r"individual|character|people|subject|he|she|they|it|is|are|was|seen|who|which|appears|"
    r"seems|to be|his|her|their|its|himself|herself|themselves|slightly|then|just|also|now)\b")
_NUM = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
        "nine": 9, "ten": 10, "once": 1, "twice": 2, "thrice": 3, "a couple of": 2, "couple": 2}


@dataclass
class Action:
    """One thing the body does, with what the words said about it (None: unspecified)."""

    primitive: str
    clause: str
    side: int | None = None          # 0 left, 1 right; None unspecified (or both, see both)
    both: bool = False
    direction: str = "forward"       # forward, backward, left, right, in_place, diag_left, diag_right
    turn: str | None = None          # left, right, around, clockwise, counterclockwise
    count: int | None = None
    several: bool = False
    steps: int | None = None
    speed: float = 1.0
    target: str = ""
    rising: bool = False
    matched_by: str = "keyword"      # keyword | similar:<word> | default

    @property
    def is_gesture(self) -> bool:
        return self.primitive in GESTURES


@dataclass
class Plan:
    """Steps in time order; the actions of one step happen together."""

    steps: list[list[Action]] = field(default_factory=list)

    def actions(self) -> list[Action]:
        return [a for step in self.steps for a in step]


def _lexicon() -> set[str]:
    words = set(_TYPOS.values()) | set(_NUM) | {
        "and", "then", "while", "before", "after", "with", "left", "right", "both", "forward",
        "forwards", "backward", "backwards", "back", "sideways", "diagonal", "diagonally",
        "clockwise", "counterclockwise", "anticlockwise", "place", "spot", "slowly", "quickly",
        "fast", "slow", "lazily", "times", "several", "arm", "arms", "hand", "hands", "leg", "legs",
        "foot", "feet", "head", "face", "mouth", "ear", "chest", "hip", "hips", "around", "up",
        "down", "steps", "step", "circle", "in", "on", "to", "of", "the", "a", "his", "her"}
    for pattern, _, _ in _PATTERNS:
        words |= set(re.findall(r"[a-z]{3,}", re.sub(r"\\[a-zA-Z]", " ", pattern)))
    for text in _DESCRIPTIONS.values():
        words |= set(text.split())
    return words


_LEXICON = _lexicon()


def normalize_text(text: str) -> str:
    """Lower case, typos fixed, near-misspellings corrected; clause punctuation kept."""
    text = text.lower().replace("-", " ").replace("'s", "")
    text = re.sub(r"[^a-z0-9.,;!? ]", " ", text)
    out = []
    for token in re.findall(r"[a-z]+|[0-9]+|[.,;!?]", text):
        if token in _TYPOS:
            token = _TYPOS[token]
        elif token.isalpha() and len(token) >= 5 and token not in _LEXICON and _stem(token) is None:
            close = difflib.get_close_matches(token, _LEXICON, n=1, cutoff=0.85)
            if close:
                token = close[0]
        out.append(token)
    text = " ".join(out)
    # "paces back and forth" is two walks with a turn between, not "back" then "forth".
    return re.sub(r"\b((?:walk|pac|jog|run|mov|stroll)\w*) (?:back and forth|to and fro|up and down)\b",
                  r"\1 forward then turns around then walks forward", text)


def _stem(word: str) -> str | None:
    """The known word ``word`` inflects (walks, walking, walked, hopping), if any."""
    cands = [word]
    if word.endswith("ing"):
        cands += [word[:-3], word[:-3] + "e", word[:-4]]
    if word.endswith("ed"):
        cands += [word[:-2], word[:-1], word[:-3]]
    if word.endswith("es"):
        cands += [word[:-2]]
    if word.endswith("s"):
        cands += [word[:-1]]
    for cand in cands:
        if len(cand) >= 3 and cand in _LEXICON:
            return cand
    return None


def _split_clauses(text: str) -> list[list[str]]:
    """Sequential groups of simultaneous clauses."""
    seq = [s.strip() for s in re.split(
        r"[.;!?,]|\b(?:and then|then|after that|afterwards|followed by|finally|next|later)\b",
        text) if s and s.strip()]
    groups: list[list[str]] = []
    for piece in seq:
        m = re.match(r"(.*)\bbefore\b(.*)", piece)
        if m and m.group(1).strip() and m.group(2).strip():
            groups += [[m.group(1).strip()], [m.group(2).strip()]]
            continue
        m = re.match(r"(.*)\bafter\b(.*)", piece)
        if m and m.group(1).strip() and m.group(2).strip():
            groups += [[m.group(2).strip()], [m.group(1).strip()]]
            continue
        if re.search(r"\b(while|as)\b", piece):
            parts = [p.strip() for p in re.split(r"\b(?:while|as)\b", piece) if p.strip()]
            groups.append(parts)
            continue
        parts = [p.strip() for p in re.split(r"\band\b", piece) if p.strip()]
        groups.append(parts if parts else [piece])
    return groups


def _count(clause: str) -> tuple[int | None, bool, int | None]:
    """(repetitions, 'several', steps) read from a clause."""
    several = bool(re.search(r"\b(several|multiple|a few|few|many|repeatedly|a number of)\b", clause))
    count = None
    m = re.search(r"\b(\d+|one|two|three|four|five|six|seven|eight|nine|ten)\s+times\b", clause)
    if m:
        count = int(m.group(1)) if m.group(1).isdigit() else _NUM[m.group(1)]
    for word, n in (("once", 1), ("twice", 2), ("thrice", 3)):
        if re.search(rf"\b{word}\b", clause):
            count = n
    steps = None
    m = re.search(r"\b(\d+|one|two|three|four|five|six|seven|eight|nine|ten|a couple of|couple)\s+(steps?|paces?|strides?)\b", clause)
    if m:
        steps = int(m.group(1)) if m.group(1).isdigit() else _NUM[m.group(1)]
    elif re.search(r"\ba few (steps|paces)\b", clause):
        steps = 3
    return count, several and count is None, steps


def _speed(clause: str) -> float:
    if re.search(r"\b(very slowly|very slow)\b", clause):
        return 0.55
    if re.search(r"\b(slowly|slow|carefully|gently|lazily|leisurely|casually|cautiously|calmly)\b", clause):
        return 0.7
    if re.search(r"\b(very quickly|very fast)\b", clause):
        return 1.5
    if re.search(r"\b(quickly|fast|rapidly|hurriedly|briskly|swiftly|energetically|vigorously|hastily)\b", clause):
        return 1.35
    return 1.0


def _parse_clause(clause: str) -> Action | None:
    text = " " + clause + " "
    content = _FILLER.sub(" ", text)
    content = re.sub(r"\s+", " ", content).strip()
    if not content:
        return None
    prim, fixed = None, {}
    for pattern, name, params in _PATTERNS:
        if re.search(pattern, text):
            prim, fixed = name, params
            break
    action = Action(primitive=prim or "idle", clause=clause.strip())
    if prim is None:
        action.primitive, action.matched_by = _nearest(content)
    for key, value in fixed.items():
        setattr(action, key, value)
    action.count, action.several, action.steps = _count(text)
    action.speed = _speed(text)
    # Sides
    limb = re.search(r"\b(left|right)\s+(arm|hand|leg|foot|knee|side)\b", text)
    if limb:
        action.side = 0 if limb.group(1) == "left" else 1
    if re.search(r"\bboth\b|\b(arms|hands)\b", text) and not limb:
        action.both = True
    # Directions and turns
    if re.search(r"\bcounter ?clockwise\b|\banti ?clockwise\b", text):
        action.turn = "counterclockwise"
    elif re.search(r"\bclockwise\b", text):
        action.turn = "clockwise"
    elif re.search(r"\b(turn(s|ing|ed)?|rotat\w*|pivot\w*|spin\w*) (\w+ )?around\b|\bturn(s|ing)? back\b|\babout face\b|\b180\b", text):
        action.turn = "around"
    elif m := re.search(r"\b(turn|rotat|pivot|spin|veer|curv|circl|arc)\w* (\w+ )?(to (the|his|her) )?(left|right)\b", text):
        action.turn = m.group(5)
    if re.search(r"\b(in place|on the spot|in position|on spot|stationary|on the same spot)\b", text):
        action.direction = "in_place"
    elif re.search(r"\bbackwards?\b|\bback\b|\breverse\b", text) and action.primitive in LOCOMOTION | {"jump", "hop", "skip"}:
        action.direction = "backward"
    elif m := re.search(r"\bdiagonal(ly)?\b(\s+(to\s+)?(the\s+)?(left|right))?", text):
        action.direction = "diag_right" if m.group(5) == "right" else "diag_left"
    elif re.search(r"\b(sideways|to the side|laterally|side to side)\b", text) or action.primitive == "sidestep":
        m = re.search(r"\b(left|right)\b", text)
        action.direction = m.group(1) if m else "left_or_right"
    elif (m := re.search(r"\b(to|toward|towards) (the|his|her) (left|right)\b", text)) and action.turn is None:
        if action.primitive in LOCOMOTION | {"jump", "hop"}:
            action.direction = m.group(3)
    elif action.turn is None and (m := re.search(r"\b(left|right)\b", text)) and action.primitive in ("turn", "spin"):
        action.turn = m.group(1)
    # Hand targets
    if action.primitive == "hand_to" and not action.target:
        m = re.search(r"\b(head|forehead|face|nose|chin|mouth|ear|chest|stomach|hips?|waist)\b", text)
        word = m.group(1) if m else "face"
        action.target = {"forehead": "head", "nose": "face", "chin": "face", "stomach": "chest",
                         "hips": "hip", "waist": "hip"}.get(word, word)
    if action.primitive == "balance" and action.side is None:
        m = re.search(r"\bon (his |her |their |the )?(left|right) (leg|foot)\b", text)
        if m:
            action.side = 0 if m.group(2) == "left" else 1
    if action.primitive == "hop" and action.side is None:
        m = re.search(r"\b(left|right)\b", text)
        if m:
            action.side = 0 if m.group(1) == "left" else 1
    return action


def _trigrams(text: str) -> Counter:
    grams: Counter = Counter()
    for word in text.split():
        w = f"  {word} "
        grams.update(w[i:i + 3] for i in range(len(w) - 2))
    return grams


def _cosine(a: Counter, b: Counter) -> float:
    num = sum(a[k] * b.get(k, 0) for k in a)
    den = (sum(v * v for v in a.values()) * sum(v * v for v in b.values())) ** 0.5
    return num / den if den else 0.0


def _nearest(content: str) -> tuple[str, str]:
    """The primitive whose description is most similar to the clause's words, or idle."""
    best, best_word, best_score = "idle", "", 0.0
    for word in content.split():
        if len(word) < 3 or word in {"and", "with", "the", "his", "her", "for"}:
            continue
        grams = _trigrams(word)
        for prim, desc in _DESCRIPTIONS.items():
            score = max(_cosine(grams, _trigrams(d)) for d in desc.split())
            if score > best_score:
                best, best_word, best_score = prim, word, score
    if best_score < 0.45:
        return "idle", "default"
    return best, f"similar:{best_word}"


def plan_text(text: str) -> Plan:
    """The plan of a caption (empty steps are dropped; a caption with no action -> idle)."""
    norm = normalize_text(text)
    plan = Plan()
    for group in _split_clauses(norm):
        actions = [a for a in (_parse_clause(c) for c in group) if a is not None]
        if not actions:
            continue
        # "walks and waves": one locomotion and gestures together happen at once.
        if len(actions) > 1 and not re.search(r"\b(while|as)\b", " ".join(group)):
            body = [a for a in actions if not a.is_gesture]
            gestures = [a for a in actions if a.is_gesture]
            if len(body) == 1 and gestures:
                plan.steps.append(actions)
            else:
                plan.steps += [[a] for a in actions]
        else:
            plan.steps.append(actions)
    if not plan.steps:
        plan.steps.append([Action(primitive="idle", clause=norm, matched_by="default")])
    return plan
