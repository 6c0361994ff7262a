"""Semantic-aware selection: the text-motion match decides among near-equal safe candidates."""

import math

import pytest

from s3 import criteria
from s3.outcome import Outcome
from s3.selection import SEMANTIC_E_TOLERANCE, select, semantic_select

PASS, CAUTION, REJECT = criteria.PASS, criteria.CAUTION, criteria.REJECT
R = ("direction", "position")


def out(i, r="direction", gate=PASS, e=0.1, error=""):
    return Outcome(request_id="r", candidate_index=i, retargeter=r, gate=gate, tracking_error=e,
                   upright=gate != REJECT, error=error)


def test_the_best_match_within_the_tolerance_of_the_best_error_wins():
    pool = [out(0, e=0.100), out(1, e=0.115), out(2, e=0.125), out(3, gate=CAUTION, e=0.05)]
    dist = {(0, "direction"): 3.0, (1, "direction"): 2.0, (2, "direction"): 1.0,
            (3, "direction"): 0.1}
    # 0.115 is within 0.02 rad of 0.100; 0.125 is not; CAUTION is a worse level whatever its e.
    assert semantic_select(pool, dist, retargeters=R).key == (1, "direction")
    assert semantic_select(pool, dist, retargeters=R, e_tolerance=0.03).key == (2, "direction")
    assert semantic_select(pool, dist, retargeters=R, e_tolerance=0.0).key == (0, "direction")
    assert SEMANTIC_E_TOLERANCE == pytest.approx(0.02)


def test_without_distances_or_on_ties_it_is_the_physics_choice():
    pool = [out(0, "direction", e=0.11), out(0, "position", e=0.10), out(1, e=0.105)]
    physics = select(pool, retargeters=R).chosen
    assert semantic_select(pool, {}, retargeters=R) is physics
    same = {o.key: 1.0 for o in pool}
    assert semantic_select(pool, same, retargeters=R) is physics
    # A NaN distance competes after every finite one.
    nan_best = {(0, "position"): math.nan, (1, "direction"): 5.0}
    assert semantic_select(pool, nan_best, retargeters=R).key == (1, "direction")


def test_rejected_and_failed_outcomes_are_never_chosen():
    pool = [out(0, gate=REJECT, e=0.01), out(1, error="diverged", e=0.0), out(2, gate=CAUTION, e=0.2)]
    dist = {(0, "direction"): 0.0, (1, "direction"): 0.0, (2, "direction"): 9.0}
    assert semantic_select(pool, dist, retargeters=R).key == (2, "direction")
    assert semantic_select([out(0, gate=REJECT)], dist, retargeters=R) is None
    assert semantic_select([], dist) is None


def test_the_strict_criterion_ranks_by_its_own_gate():
    a = Outcome(request_id="r", candidate_index=0, retargeter="direction", gate=PASS,
                tracking_error=0.10, upright=True, tracked_strict=False, gate_strict=REJECT)
    b = Outcome(request_id="r", candidate_index=1, retargeter="direction", gate=PASS,
                tracking_error=0.20, upright=True, tracked_strict=True, gate_strict=PASS)
    dist = {(0, "direction"): 0.0, (1, "direction"): 1.0}
    assert semantic_select([a, b], dist).key == (0, "direction")
    assert semantic_select([a, b], dist, criterion="strict").key == (1, "direction")


@pytest.mark.parametrize("tol", [-0.01, math.nan, math.inf])
def test_a_bad_tolerance_is_refused(tol):
    with pytest.raises(ValueError, match="e_tolerance"):
        semantic_select([out(0)], {}, e_tolerance=tol)
