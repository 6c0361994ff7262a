"""Retargeters by name."""

from __future__ import annotations

from s3.g1_model import G1Model

from s3.retarget.base import RetargetError, Retargeter

RETARGETERS = ("direction", "position")


def make_retargeter(name: str, g1: G1Model) -> Retargeter:
    """The retargeter called ``name`` for robot model ``g1``."""
    if name == "direction":
        from s3.retarget.direction_matching import DirectionMatchingRetargeter
        return DirectionMatchingRetargeter(g1)
    if name == "position":
        from s3.retarget.position_matching import PositionMatchingRetargeter
        return PositionMatchingRetargeter(g1)
    raise RetargetError(f"unknown retargeter {name!r}; known: {', '.join(RETARGETERS)}")
