"""The outcome of one verified reference: the core type behind ``s3_msgs/RolloutOutcome``.

The selector ranks these, the bridge checks a clip against them, reports and logs tabulate
them. Field meanings and units are those of :class:`s3.criteria.Verdict`; ``reference_hash``
is :func:`s3.robot_reference.reference_hash` of the reference that was rolled out.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from s3 import criteria


@dataclass
class Outcome:
    """One rollout's verdict, keyed by (request_id, candidate_index, retargeter).

    risk_features: (6,) the kinematic risk features of the reference in
        ``s3.risk_features.FEATURE_NAMES`` order, or None when not computed.
    error: non-empty when the rollout itself failed (the verdict fields are then void and the
        gate is REJECT).
    num_candidates, num_retargeters: N of the request and how many retargeters ran per
        candidate, as the reference reported them (0 = unknown).
    reference_lag: s the policy's own reference clock was behind the rollout's at its end (a
        controller that paused its reference; 0 for policies that keep the timeline's clock).
        The rollout goes on until that clock has reached the end, at most
        ``s3.stance_blend.MAX_CLOCK_LAG_SECONDS`` beyond it; ``lag_bound_hit``: it stopped
        there with the clock still behind.
    achieved_q (T', 29) rad, achieved_base_pos (T', 3) m, achieved_base_quat (T', 4) wxyz at
        ``fps``: the simulated trajectory, or None when not carried.
    """

    request_id: str
    candidate_index: int
    retargeter: str
    gate: int = criteria.REJECT
    upright: bool = False
    tracked: bool = False
    tracking_error: float = float("nan")
    min_pelvis_height: float = float("nan")
    max_tilt: float = float("nan")
    max_joint_rate: float = float("nan")
    max_joint_rate_rollout: float = float("nan")
    start_deviation: float = float("nan")
    above_export_floor: bool = False
    fallen_reason: str = ""
    failed_part: str = ""
    time_of_fall: float = -1.0
    base_error_mean: float = float("nan")
    base_error_max: float = float("nan")
    heading_error_max: float = float("nan")
    travel_asked: float = float("nan")
    travel_achieved: float = float("nan")
    tracked_strict: bool = False
    gate_strict: int = criteria.REJECT
    reference_lag: float = 0.0
    lag_bound_hit: bool = False
    policy: str = ""
    policy_is_deployment: bool = False
    verifier_id: str = ""
    error: str = ""
    compute_time: float = 0.0
    reference_hash: str = ""
    num_candidates: int = 0
    num_retargeters: int = 0
    risk_features: np.ndarray | None = None
    fps: float = 0.0
    achieved_q: np.ndarray | None = None
    achieved_base_pos: np.ndarray | None = None
    achieved_base_quat: np.ndarray | None = None

    @property
    def key(self) -> tuple[int, str]:
        """(candidate_index, retargeter): one outcome per key and request."""
        return (self.candidate_index, self.retargeter)

    @property
    def gate_name(self) -> str:
        return criteria.GATE_NAMES[self.gate]

    @property
    def gate_strict_name(self) -> str:
        return criteria.GATE_NAMES[self.gate_strict]

    @property
    def travel_ratio(self) -> float:
        """Travel achieved over travel asked (NaN when too little was asked)."""
        return criteria.travel_ratio(self.travel_asked, self.travel_achieved)

    @property
    def failure_reason(self) -> str:
        """Why this outcome may not be executed ('' if it may)."""
        if self.error:
            return f"rollout failed: {self.error}"
        if self.gate == criteria.REJECT:
            why = self.fallen_reason or "gate REJECT"
            return f"fell ({why}) in {self.failed_part or 'the rollout'}" if not self.upright else why
        return ""


def outcome_from_verdict(v: criteria.Verdict, *, request_id: str, candidate_index: int,
                         retargeter: str, **extra) -> Outcome:
    """An Outcome holding ``v``'s fields; ``extra`` sets the others (policy, hash, ...)."""
    carried = {f.name for f in fields(Outcome)}  # the verdict's ``fallen`` is ``not upright``
    values = {f.name: getattr(v, f.name) for f in fields(criteria.Verdict) if f.name in carried}
    return Outcome(request_id=request_id, candidate_index=candidate_index, retargeter=retargeter,
                   **values, **extra)


