"""The interface every retargeter implements."""

from __future__ import annotations

import abc

from s3.errors import S3Error
from s3.humanml3d import MotionClip
from s3.robot_reference import RobotReference


class RetargetError(S3Error):
    """A candidate that cannot be retargeted (bad joints, too short, not human-sized)."""


class Retargeter(abc.ABC):
    """Turns a HumanML3D-contract human motion into a 50 Hz G1 reference."""

    name: str = ""

    @abc.abstractmethod
    def retarget(self, clip: MotionClip) -> RobotReference:
        """The G1 reference of ``clip``; raises RetargetError naming the problem."""
