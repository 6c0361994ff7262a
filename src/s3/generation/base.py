"""The interface every generator backend implements."""

from __future__ import annotations

import abc
from collections.abc import Sequence

from s3.errors import S3Error
from s3.humanml3d import MotionClip


class GenerationError(S3Error):
    """A request a backend cannot serve (bad prompt, missing file, ...); the message says why."""


class GeneratorBackend(abc.ABC):
    """Turns a prompt and a seed into a :class:`MotionClip` in the HumanML3D contract.

    Deterministic: the same (prompt, seed) gives the same clip.
    """

    name: str = ""
    batched: bool = False
    """True: ``generate_batch`` samples all seeds at once (publish after the batch)."""
    accepts_duration: bool = False
    """True: the backend takes a requested duration (request option ``duration_s``)."""

    @abc.abstractmethod
    def generate(self, prompt: str, seed: int) -> MotionClip:
        """One clip for ``prompt`` sampled with ``seed``; raises GenerationError."""

    def generate_batch(self, prompt: str, seeds: Sequence[int],
                       duration_s: float | None = None) -> list[MotionClip]:
        """Clips for several seeds (backends with batched models override this).

        ``duration_s`` is only given to backends with ``accepts_duration``.
        """
        return [self.generate(prompt, s) for s in seeds]
