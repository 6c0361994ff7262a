"""A test policy with a private reference clock that pauses, as ``wbc`` does while it holds a
lift-off back: the rollout and the bridge must run on until its clock has reached the end."""

from __future__ import annotations

import numpy as np

from s3 import g1_spec
from s3.policies.base import Policy, PolicyCommand, RobotState
from s3.robot_reference import RobotReference


class PausingPolicy(Policy):
    """PD to the reference (SONIC's gains) on a clock that stands still for ``pauses[i]`` ticks
    once robot i is given frame ``at``. Logs, per robot, the frames it was given and the
    reference frames it tracked."""

    name = "pausing"

    def __init__(self, pauses: list[int] | int, at: int = 200) -> None:
        self.pauses = [pauses] if isinstance(pauses, int) else list(pauses)
        self.at = at

    def reset(self, references: list[RobotReference]) -> None:
        self.references = references
        self.lag = np.zeros(len(references), dtype=np.int64)
        self.given: list[list[int]] = [[] for _ in references]
        self.tracked: list[list[int]] = [[] for _ in references]

    def act(self, state: RobotState, frame: np.ndarray) -> PolicyCommand:
        q, dq = [], []
        for i, (r, f) in enumerate(zip(self.references, frame)):
            k = int(min(max(int(f) - self.lag[i], 0), r.num_frames - 1))
            self.given[i].append(int(f))
            self.tracked[i].append(k)
            q.append(r.joint_pos[k])
            dq.append(r.joint_vel[k])
            pause = self.pauses[i % len(self.pauses)]
            if f >= self.at and self.lag[i] < pause:
                self.lag[i] += 1   # the next tick tracks the same frame again
        b = len(self.references)
        return PolicyCommand(q_target=np.array(q), dq_target=np.array(dq),
                             kp=np.tile(g1_spec.KP, (b, 1)), kd=np.tile(g1_spec.KD, (b, 1)),
                             tau_ff=np.zeros((b, 29)))

    def reference_lag(self, robots: int) -> np.ndarray:
        return self.lag.copy()
