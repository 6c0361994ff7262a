"""``wbc``'s QP in least-distance form (``s3.policies.wbc_qp``): it solves the QP the module
docstring states, from a cold start and from the last tick's active set alike, and refuses what
has no solution without raising."""

import daqp
import numpy as np
import pytest

from s3.policies.wbc_qp import WholeBodyQP

NV = 35
W_BETA = 1e-6


def _problem(rng: np.random.Generator, nb: int):
    """A QP of wbc's shape: random tasks, a symmetric positive definite inertia, a bias whose
    floating-base part (gravity) the contact forces must carry."""
    jt = rng.normal(size=(18, NV))
    hq = jt.T @ (rng.uniform(1.0, 100.0, size=18)[:, None] * jt) + 1e-3 * np.eye(NV)
    gq = rng.normal(size=NV) * 10.0
    a = rng.normal(size=(NV, NV))
    mass = a @ a.T / NV + np.eye(NV)
    bias = rng.normal(size=NV) * 5.0
    bias[2] = 300.0                      # N, the weight the feet carry
    force_map = rng.normal(size=(NV, nb)) * 0.3
    force_map[2] = rng.uniform(0.5, 1.0, size=nb)   # every force coefficient pushes up
    return hq, gq, mass, bias, force_map


def _reference_solution(hq, gq, mass, bias, force_map, tau_max):
    """The same QP handed to DAQP as it is written (x = [beta, qdd]), no transformation."""
    nb = force_map.shape[1]
    h = np.zeros((nb + NV, nb + NV))
    h[:nb, :nb] = W_BETA * np.eye(nb)
    h[nb:, nb:] = hq
    f = np.concatenate([np.zeros(nb), gq])
    a = np.concatenate([-force_map, mass], axis=1)
    upper = np.concatenate([np.full(nb, 1e20), -bias[:6], tau_max - bias[6:]])
    lower = np.concatenate([np.zeros(nb), -bias[:6], -tau_max - bias[6:]])
    sense = np.zeros(nb + NV, dtype=np.int32)
    sense[nb:nb + 6] = 5
    x, _, exitflag, _ = daqp.solve(h, f, a, upper, lower, sense)
    assert exitflag >= 1
    return x[:nb], x[nb:]


@pytest.mark.parametrize("nb", [0, 16, 32])
def test_equals_the_untransformed_qp_cold_and_warm(nb):
    rng = np.random.default_rng(nb)
    tau_max = np.full(NV - 6, 1e4)
    qp = WholeBodyQP(NV, W_BETA, tau_max)
    base = _problem(rng, nb)
    for tick in range(5):     # the first solve is cold, the later ones start warm
        hq, gq, mass, bias, force_map = base
        gq = gq + tick * rng.normal(size=NV)        # consecutive ticks differ a little
        beta_ref, qdd_ref = _reference_solution(hq, gq, mass, bias, force_map, tau_max)
        beta, qdd = qp.solve(hq, gq, mass, bias, force_map)
        np.testing.assert_allclose(qdd, qdd_ref, atol=1e-4 * max(1.0, np.abs(qdd_ref).max()))
        assert (beta >= -1e-3).all()
        # The floating base's dynamics hold: M_u qdd - (Jc^T G)_u beta = -h_u.
        np.testing.assert_allclose(mass[:6] @ qdd - force_map[:6] @ beta, -bias[:6], atol=1e-6)


def test_torque_bounds_hold():
    rng = np.random.default_rng(3)
    tau_max = np.full(NV - 6, 5.0)
    hq, gq, mass, bias, force_map = _problem(rng, 32)
    beta, qdd = WholeBodyQP(NV, W_BETA, tau_max).solve(hq, gq * 100.0, mass, bias, force_map)
    tau = mass[6:] @ qdd + bias[6:] - force_map[6:] @ beta
    assert (np.abs(tau) <= tau_max + 1e-5).all()


def test_a_cost_that_is_not_positive_definite_has_no_solution():
    rng = np.random.default_rng(4)
    hq, gq, mass, bias, force_map = _problem(rng, 16)
    hq[0, 0] = -1.0
    assert WholeBodyQP(NV, W_BETA, np.full(NV - 6, 1e4)).solve(hq, gq, mass, bias, force_map) is None


def test_a_failed_solve_has_no_solution_and_the_next_one_solves():
    rng = np.random.default_rng(5)
    tau_max = np.full(NV - 6, 1e4)
    qp = WholeBodyQP(NV, W_BETA, tau_max)
    hq, gq, mass, bias, force_map = _problem(rng, 16)
    qp.solve(hq, gq, mass, bias, force_map)             # a workspace with an active set
    bad = gq.copy()
    bad[3] = np.nan                                      # a state estimate gone bad
    assert qp.solve(hq, bad, mass, bias, force_map) is None
    beta_ref, qdd_ref = _reference_solution(hq, gq, mass, bias, force_map, tau_max)
    beta, qdd = qp.solve(hq, gq, mass, bias, force_map)
    np.testing.assert_allclose(qdd, qdd_ref, atol=1e-4 * max(1.0, np.abs(qdd_ref).max()))
