"""The selection of one request's pool and the paper's other arms, on hand-made tables."""

import math

import numpy as np
import pytest

from s3 import criteria
from s3.outcome import Outcome
from s3.risk_features import RISK_SIGNS
from s3.selection import CRITERIA, RiskNormalizer, choices_by_criterion, paper_rank, select

PASS, CAUTION, REJECT = criteria.PASS, criteria.CAUTION, criteria.REJECT
R = ("direction", "position")


def out(i, r="direction", gate=PASS, e=0.1, error="", features=None, **kw):
    return Outcome(request_id="r", candidate_index=i, retargeter=r, gate=gate, tracking_error=e,
                   upright=gate != REJECT, error=error,
                   risk_features=None if features is None else np.asarray(features, float), **kw)


def test_lexicographic_gate_then_error_over_the_union_of_retargeters():
    pool = [out(0, "direction", CAUTION, 0.01), out(0, "position", PASS, 0.20),
            out(1, "direction", PASS, 0.15), out(1, "position", REJECT, 0.001)]
    s = select(pool, retargeters=R)
    assert s.has_choice and s.chosen.key == (1, "direction")
    assert "candidate 1 / direction" in s.reason and "PASS" in s.reason
    assert s.criterion == "paper" and s.num_expected == 4 and s.num_missing == 0
    # The table is ordered by candidate, then retargeter order.
    assert [o.key for o in s.outcomes] == [(0, "direction"), (0, "position"), (1, "direction"),
                                           (1, "position")]


def test_ties_go_to_the_lower_candidate_then_the_retargeter_order_given():
    pool = [out(2, "direction", PASS, 0.1), out(1, "position", PASS, 0.1),
            out(1, "direction", PASS, 0.1)]
    assert select(pool, retargeters=R).chosen.key == (1, "direction")
    assert select(pool, retargeters=("position", "direction")).chosen.key == (1, "position")
    # Insertion order does not matter.
    assert select(pool[::-1], retargeters=R).chosen.key == (1, "direction")


def test_nan_error_ranks_after_numbers_within_its_gate():
    pool = [out(0, gate=PASS, e=float("nan")), out(1, gate=PASS, e=0.29)]
    assert select(pool, retargeters=R).chosen.key == (1, "direction")
    assert paper_rank(pool[0]) == (PASS, math.inf)


def test_all_reject_has_no_choice_and_names_the_best_candidates_failure():
    pool = [out(0, gate=REJECT, e=0.3, fallen_reason="pelvis below 0.25 m", failed_part="clip"),
            out(1, gate=REJECT, e=0.2, fallen_reason="tilt above 60 deg", failed_part="blend_in"),
            out(2, error="policy diverged")]
    s = select(pool, retargeters=R)
    assert not s.has_choice and s.chosen is None
    assert "all 3 outcomes REJECT" in s.reason
    assert pool[1].failure_reason in s.reason and "tilt above 60 deg" in s.reason
    assert not s.oracle_any_pass


def test_rollout_errors_are_never_chosen_even_with_a_pass_gate():
    errored = out(0, gate=PASS, e=0.0, error="rollout failed")
    s = select([errored, out(1, gate=CAUTION, e=0.25)], retargeters=R)
    assert s.chosen.key == (1, "direction")
    only = select([errored], retargeters=R)
    assert not only.has_choice and "rollout failed" in only.reason
    assert not only.oracle_any_pass  # an errored PASS is no pass


def test_one_candidate():
    s = select([out(0, gate=CAUTION, e=0.12)], retargeters=("direction",), prompt="wave")
    assert s.chosen.key == (0, "direction") and s.prompt == "wave"
    assert s.first_sample is s.chosen and s.first_sample_retargeter == "direction"
    assert not s.oracle_any_pass


def test_missing_outcomes_are_counted_and_the_first_sample_may_be_missing():
    pool = [out(1, "position", PASS, 0.1), out(2, "direction", CAUTION, 0.1)]
    s = select(pool, retargeters=R, num_expected=6)
    assert s.num_expected == 6 and s.num_missing == 4 and "4 of 6 missing" in s.reason
    assert s.first_sample is None and s.first_sample_retargeter == "direction"
    empty = select([], retargeters=R, num_expected=4)
    assert not empty.has_choice and empty.num_missing == 4 and "no outcome arrived" in empty.reason


def test_first_sample_is_candidate_zero_with_the_first_retargeter():
    pool = [out(0, "direction", REJECT, 0.4), out(0, "position", PASS, 0.1)]
    s = select(pool, retargeters=R)
    assert s.first_sample.key == (0, "direction") and s.first_sample.gate == REJECT
    # Without an order, retargeters are taken by name.
    assert select(pool).first_sample_retargeter == "direction"


def test_oracle_any_pass():
    assert select([out(0, gate=CAUTION), out(1, gate=PASS)]).oracle_any_pass
    assert not select([out(0, gate=CAUTION), out(1, gate=REJECT)]).oracle_any_pass


def test_repeated_key_and_unknown_criterion_are_errors():
    with pytest.raises(ValueError, match=r"\(0, 'direction'\) appears more than once"):
        select([out(0), out(0)])
    with pytest.raises(ValueError, match="unknown selection criterion 'lenient'.*paper, strict"):
        select([out(0)], criterion="lenient")


def test_a_new_criterion_is_one_registry_entry(monkeypatch):
    # E.g. a stricter one that rejects what was not tracked.
    monkeypatch.setitem(CRITERIA, "tracked", lambda o: (REJECT, math.inf) if not o.tracked
                        else paper_rank(o))
    pool = [out(0, gate=PASS, e=0.05, tracked=False), out(1, gate=CAUTION, e=0.2, tracked=True)]
    assert select(pool, criterion="tracked").chosen.key == (1, "direction")
    none = select(pool[:1], criterion="tracked")
    assert not none.has_choice and "rejected by criterion 'tracked'" in none.reason


# --- the running normaliser and the kinematic arm ------------------------------------------

FEATURES = np.array([[0.10, 0.5, 0.70, 0.00, 3.0, 0.20],
                     [0.40, 1.5, 0.55, 0.10, 9.0, 0.50],
                     [0.20, 0.2, 0.78, 0.00, 2.0, 0.10],
                     [0.25, 0.9, 0.60, 0.05, 6.0, 0.35],
                     [0.15, 0.4, 0.74, 0.00, 4.0, 0.30]])


def test_normaliser_statistics_match_numpy():
    n = RiskNormalizer()
    for i, f in enumerate(FEATURES, start=1):
        n.observe(f)
        assert n.count == i
        np.testing.assert_allclose(n.mean, FEATURES[:i].mean(axis=0), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(n.std, FEATURES[:i].std(axis=0), rtol=1e-12, atol=1e-15)
    z = (FEATURES[1] - FEATURES.mean(0)) / FEATURES.std(0)
    assert n.score(FEATURES[1]) == pytest.approx(float(np.mean(RISK_SIGNS * z)), rel=1e-12)


def test_normaliser_sign_alignment_makes_a_low_pelvis_risky():
    n = RiskNormalizer()
    for f in FEATURES:
        n.observe(f)
    low = FEATURES.mean(0).copy()
    low[2] -= 0.1  # only the pelvis is lower than average
    assert n.score(low) > 0 > n.score(FEATURES.mean(0) + np.array([0, 0, 0.1, 0, 0, 0]))


def test_constant_feature_scores_zero_and_bad_features_are_refused():
    n = RiskNormalizer()
    for _ in range(3):
        n.observe(np.ones(6))
    assert n.score(np.ones(6)) == 0.0 and n.score(np.full(6, 5.0)) == 0.0
    with pytest.raises(ValueError, match="shape"):
        n.observe(np.ones(5))
    with pytest.raises(ValueError, match="NaN"):
        n.observe(np.array([1, 2, np.nan, 0, 0, 0]))


def test_kinematic_best_is_the_lowest_mean_z_score_over_everything_seen():
    n = RiskNormalizer()
    for f in FEATURES:  # earlier requests
        n.observe(f)
    pool = [out(0, features=FEATURES[1]), out(1, features=FEATURES[2]),
            out(2, features=FEATURES[3]), out(3)]  # candidate 3 has no features
    for o in pool[:3]:
        n.observe(o.risk_features)
    s = select(pool, normalizer=n, retargeters=R)
    assert s.kinematic_best.key == (1, "direction")  # the calmest motion
    # Each is the mean sign-aligned z over all 8 observations.
    seen = np.vstack([FEATURES, FEATURES[1:4]])
    scores = [np.mean(RISK_SIGNS * (f - seen.mean(0)) / seen.std(0)) for f in FEATURES[1:4]]
    assert int(np.argmin(scores)) == 1
    assert select(pool, retargeters=R).kinematic_best is None  # no normaliser: not computed
    assert select([out(0)], normalizer=n).kinematic_best is None  # no features


def test_kinematic_ties_follow_the_tie_break():
    n = RiskNormalizer()
    for f in FEATURES:
        n.observe(f)
    pool = [out(1, "position", features=FEATURES[2]), out(1, "direction", features=FEATURES[2])]
    assert select(pool, normalizer=n, retargeters=R).kinematic_best.key == (1, "direction")


def test_summary_is_plain_values():
    s = select([out(0, gate=PASS, e=0.1)], retargeters=("direction",))
    summary = s.summary()
    assert summary["chosen"] == {"candidate_index": 0, "retargeter": "direction", "gate": "PASS",
                                 "tracking_error": pytest.approx(0.1)}
    assert summary["kinematic_best"] is None and summary["oracle_any_pass"] is True


def test_strict_criterion_rejects_a_candidate_whose_base_did_not_follow():
    # Candidate 0 stood still while its reference walked (paper: PASS, lower e); candidate 1
    # walked with it (a little more joint error).
    still = Outcome(request_id="r", candidate_index=0, retargeter="direction", gate=criteria.PASS,
                    upright=True, tracked=True, tracking_error=0.05, base_error_max=1.6,
                    tracked_strict=False, gate_strict=criteria.REJECT)
    walks = Outcome(request_id="r", candidate_index=1, retargeter="direction", gate=criteria.PASS,
                    upright=True, tracked=True, tracking_error=0.09, base_error_max=0.12,
                    tracked_strict=True, gate_strict=criteria.PASS)
    assert select([still, walks], criterion="paper").chosen is still
    assert select([still, walks], criterion="strict").chosen is walks
    assert select([still], criterion="strict").chosen is None
    assert choices_by_criterion([still, walks]) == {"paper": still, "strict": walks}
