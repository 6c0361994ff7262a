"""Generator backends: each turns (prompt, seed) into a HumanML3D-contract MotionClip.

``make_backend(name, **options)`` builds one by name; ``BACKENDS`` lists the names.
"""

from __future__ import annotations

from s3.generation.base import GeneratorBackend, GenerationError

BACKENDS = ("procedural", "file", "momask")


def make_backend(name: str, **options) -> GeneratorBackend:
    """The backend called ``name``; raises GenerationError naming the known ones."""
    if name == "procedural":
        from s3.generation.procedural import ProceduralBackend
        return ProceduralBackend(**options)
    if name == "file":
        from s3.generation.file import FileBackend
        return FileBackend(**options)
    if name == "momask":
        from s3.generation.momask_backend import MomaskBackend
        return MomaskBackend(**options)
    raise GenerationError(f"unknown generator backend {name!r}; known: {', '.join(BACKENDS)}")


__all__ = ["BACKENDS", "GeneratorBackend", "GenerationError", "make_backend"]
