"""Checking prompt requests before any work starts (pure: no ROS types)."""

from __future__ import annotations

from dataclasses import dataclass

from s3.bounds import text_problem
from s3.selection import CHOOSE_OPTION

from s3.generation import BACKENDS
from s3.generation.base import GenerationError


@dataclass(frozen=True)
class GeneratorLimits:
    """What the generator accepts (ROS parameters of the node)."""

    default_num_candidates: int = 8
    max_num_candidates: int = 32
    max_prompt_chars: int = 500
    default_backend: str = "procedural"


@dataclass(frozen=True)
class CheckedRequest:
    """A request that passed the checks: N resolved, backend chosen."""

    text: str
    num_candidates: int
    seed: int
    backend: str
    duration_s: float | None = None


def check_request(text: str, num_candidates: int, seed: int, options: dict[str, str],
                  limits: GeneratorLimits) -> CheckedRequest:
    """The request as the generator will serve it; raises GenerationError naming the problem.

    ``num_candidates`` 0 is the message's unset value and means the default; negative or above
    the maximum is refused.
    """
    if not text or not text.strip():
        raise GenerationError("the prompt is empty (or only whitespace)")
    problem = text_problem(text)
    if problem:
        raise GenerationError(problem)
    if len(text) > limits.max_prompt_chars:
        raise GenerationError(f"the prompt has {len(text)} characters; at most "
                              f"{limits.max_prompt_chars} are accepted")
    n = limits.default_num_candidates if num_candidates == 0 else num_candidates
    if n < 1:
        raise GenerationError(f"num_candidates is {num_candidates}; it must be at least 1 "
                              "(0 means the default)")
    if n > limits.max_num_candidates:
        raise GenerationError(f"num_candidates is {n}; the maximum is {limits.max_num_candidates} "
                              "(parameter max_num_candidates)")
    backend = options.get("generator", "") or limits.default_backend
    if backend not in BACKENDS:
        raise GenerationError(f"unknown generator backend {backend!r}; known: {', '.join(BACKENDS)}")
    unknown = set(options) - set(REQUEST_OPTIONS)
    if unknown:
        raise GenerationError(f"unknown request options {sorted(unknown)}; known: "
                              f"{', '.join(REQUEST_OPTIONS)}")
    duration = _duration(options.get("duration_s", ""), backend)
    _check_seeds(int(seed), n)
    return CheckedRequest(text=text.strip(), num_candidates=n, seed=int(seed), backend=backend,
                          duration_s=duration)


"""The control characters a prompt may hold: ordinary whitespace."""
SEED_RANGE = (-2**63, 2**63 - 1)
"""Seeds every backend takes and every candidate's int64 ``seed`` field carries (procedural
hashes the low 32 bits, momask's torch.manual_seed takes int64, file takes it modulo the folder
size); candidate i uses seed + i, so seed + N - 1 must stay inside."""


def _check_seeds(seed: int, n: int) -> None:
    """Refuse a base seed whose candidates' seeds seed .. seed + n - 1 leave ``SEED_RANGE``."""
    low, high = SEED_RANGE
    if seed < low or seed + n - 1 > high:
        raise GenerationError(f"seed {seed} is out of range: candidate i uses seed + i, and "
                              f"seed + {n - 1} must stay within the int64 range {low} .. {high}")


REQUEST_OPTIONS = ("generator", "duration_s", CHOOSE_OPTION)
"""Keys a PromptRequest's options may carry (``choose`` is the selector's: the operator's
forced choice, checked there)."""
DURATION_BACKENDS = ("momask",)
"""Backends that take a requested duration (the others decide it from the prompt or file)."""
MAX_DURATION_S = 9.8
"""s, MoMask's longest motion: 196 frames at 20 fps (HumanML3D's maximum)."""


def _duration(value: str, backend: str) -> float | None:
    """The ``duration_s`` option in seconds, or None when absent; GenerationError if bad."""
    if not value.strip():
        return None
    if backend not in DURATION_BACKENDS:
        raise GenerationError(f"the {backend} backend does not take duration_s (only "
                              f"{', '.join(DURATION_BACKENDS)} does)")
    try:
        duration = float(value)
    except ValueError:
        raise GenerationError(f"duration_s {value!r} is not a number of seconds") from None
    if not 0.2 <= duration <= MAX_DURATION_S:
        raise GenerationError(f"duration_s {duration:g} is outside 0.2..{MAX_DURATION_S:g} s "
                              "(MoMask's motion lengths)")
    return duration
