"""MoMask's ``opt.txt`` option files, read the way the released code reads them.

Each line between the ``------------ Options -------------`` and ``-------------- End
----------------`` markers is ``key: value``. ``True``/``False`` become bools, values like
``0.2`` floats, digit strings ints, everything else stays a string (so ``vq_norm: None`` is the
string ``"None"`` and ``milestones: [50000]`` a string), as momask-codes' ``utils/get_opt.py``
does (research/momask.md 1.1).
"""

from __future__ import annotations

import re
from pathlib import Path

_FLOAT = re.compile(r"^[-+]?[0-9]+\.[0-9]+$")
_MARKERS = ("------------ Options -------------", "-------------- End ----------------", "")


class OptionsError(ValueError):
    """An ``opt.txt`` that cannot be read; the message names the file and line."""


def parse_value(text: str) -> bool | int | float | str:
    """One option value, typed like momask-codes' get_opt (signs are ignored by its checks)."""
    if text in ("True", "False"):
        return text == "True"
    bare = text.strip().lstrip("-").lstrip("+")
    if _FLOAT.match(bare):
        return float(text)
    if bare.isdigit():
        return int(text)
    return text


def read_opt(path: str | Path) -> dict[str, bool | int | float | str]:
    """The options of one ``opt.txt``; raises OptionsError naming a malformed line."""
    path = Path(path)
    options: dict[str, bool | int | float | str] = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if line.strip() in _MARKERS:
            continue
        key, sep, value = line.partition(": ")
        if not sep or not key:
            raise OptionsError(f"{path}:{number}: expected 'key: value', got {line!r}")
        options[key] = parse_value(value)
    return options


def require(options: dict, keys: tuple[str, ...], path: str | Path) -> None:
    """Raise OptionsError if any of ``keys`` is missing from the options read from ``path``."""
    missing = [k for k in keys if k not in options]
    if missing:
        raise OptionsError(f"{path}: missing option(s) {', '.join(missing)}")
