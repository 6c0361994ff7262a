"""The whole-body controller's QP, solved by DAQP in least-distance form from the last tick's
active set.

The QP of ``wbc`` (module docstring there) over ``x = [beta (nb), qdd (nv)]``::

    min  1/2 x' blockdiag(w_beta I, Hq) x + gq' qdd
    s.t. M_u qdd - (Jc^T G)_u beta = -h_u                  (floating base, 6 equalities)
         -tau_max - h_a <= M_a qdd - (Jc^T G)_a beta <= tau_max - h_a   (actuated rows)
         beta >= 0

is handed to DAQP already in its least-distance form: with ``Hq = L L'`` (LAPACK Cholesky) and
``u = [sqrt(w_beta) beta, L' qdd]`` the cost is ``1/2 |u|^2 + (L^-1 gq)' u_q`` and the rows become
``[-(Jc^T G) / sqrt(w_beta), M L^-T]`` (``M L^-T = (L^-1 M)'``, M symmetric). DAQP's own setup
would factorise the 67-variable Hessian in plain C on every tick (~0.12 ms of its ~0.13 ms);
LAPACK does the 35 x 35 part in microseconds, and DAQP's workspace, whose Hessian is now the
identity, is kept: each tick updates its rows, cost and bounds and starts from the previous
tick's active set (consecutive ticks' QPs differ little). The optimum is unique (strictly
convex), so the warm start changes the result only within DAQP's tolerances; ``beta >= 0``
holds in units of ``sqrt(w_beta) beta`` to DAQP's primal tolerance (1e-6), i.e. beta >= -1e-3
at ``w_beta`` 1e-6, a thousandth of a newton.
"""

from __future__ import annotations

import math

import daqp
import numpy as np
from scipy.linalg import lapack

_INF = 1e20
_EQUALITY = 5     # DAQP's sense flag of an equality row
_FLOATING = 6     # the floating base's coordinates, the first rows of the dynamics


class WholeBodyQP:
    """One robot's QP: a DAQP workspace per number of contact-force variables ``nb`` (0, 16 or
    32), each kept across ticks for its warm start. Make a new one per rollout, so a rollout
    never starts from another's active set (rollouts stay bit-identical across runs)."""

    def __init__(self, nv: int, w_beta: float, tau_max: np.ndarray) -> None:
        """nv: generalized velocities (the floating base's 6 first); w_beta: the force
        coefficients' weight; tau_max (nv - 6,) N m, the effort limits."""
        self._nv = nv
        self._beta_scale = 1.0 / np.sqrt(w_beta)    # beta = u_beta * _beta_scale
        self._tau_max = np.asarray(tau_max, dtype=float)
        self._factor = np.zeros((nv, nv))
        self._models: dict[int, daqp.Model] = {}
        self._rows: dict[int, np.ndarray] = {}      # (nv, nb + nv) least-distance rows, reused
        self._upper: dict[int, np.ndarray] = {}
        self._lower: dict[int, np.ndarray] = {}
        self._cost: dict[int, np.ndarray] = {}      # (nb + nv,) the linear cost, reused

    def solve(self, hq: np.ndarray, gq: np.ndarray, mass: np.ndarray, bias: np.ndarray,
              force_map: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The optimum ``(beta (nb,), qdd (nv,))``, or None where the QP has no solution (Hq not
        positive definite, DAQP fails or returns non-finite values).

        hq (nv, nv), gq (nv,): the acceleration cost; mass (nv, nv): the joint-space inertia M
        (symmetric); bias (nv,) N / N m: h; force_map (nv, nb): Jc^T G, generalized forces of the
        force coefficients (nb = 0 without stance feet)."""
        nv, nb = self._nv, force_map.shape[1]
        # U = L' in place in a buffer (its transpose is Fortran-ordered: LAPACK copies nothing).
        self._factor[:] = hq
        upper_factor, info = lapack.dpotrf(self._factor.T, lower=0, clean=1, overwrite_a=1)
        if info != 0:
            return None
        u_inv, info = lapack.dtrtri(upper_factor, lower=0, overwrite_c=1)   # U^-1 = L^-T
        if info != 0:
            return None
        if nb not in self._rows:
            self._rows[nb] = np.zeros((nv, nb + nv))
            self._upper[nb] = np.concatenate([np.full(nb, _INF), np.zeros(nv)])
            self._lower[nb] = np.zeros(nb + nv)
            self._cost[nb] = np.zeros(nb + nv)
        # (DAQP's workspace may point into these arrays: they live as long as it does.)
        rows, upper, lower, f = self._rows[nb], self._upper[nb], self._lower[nb], self._cost[nb]
        np.multiply(force_map, -self._beta_scale, out=rows[:, :nb])
        np.matmul(mass, u_inv, out=rows[:, nb:])                 # M L^-T
        np.matmul(gq, u_inv, out=f[nb:])                         # L^-1 gq
        upper[nb:nb + _FLOATING] = -bias[:_FLOATING]
        lower[nb:nb + _FLOATING] = -bias[:_FLOATING]
        np.subtract(self._tau_max, bias[_FLOATING:], out=upper[nb + _FLOATING:])
        np.subtract(-self._tau_max, bias[_FLOATING:], out=lower[nb + _FLOATING:])
        model = self._models.get(nb)
        if model is None:
            model = daqp.Model()
            sense = np.zeros(nb + nv, dtype=np.int32)
            sense[nb:nb + _FLOATING] = _EQUALITY
            model.setup(np.eye(nb + nv), f, rows, upper, lower, sense)
            self._models[nb] = model
        else:
            model.update(f=f, A=rows, bupper=upper, blower=lower)
        u, _, exitflag, _ = model.solve()
        if exitflag < 1 or not math.isfinite(u.sum()):   # (a NaN or inf makes the sum one)
            del self._models[nb]      # no warm start from a failed solve's active set
            return None
        qdd = u_inv @ u[nb:]
        return u[:nb] * self._beta_scale, qdd
