"""The ``wbc`` controller's reference DCM trajectory (linear inverted pendulum, world frame).

The divergent component of motion of the LIPM, xi = c + c_dot / omega, obeys
xi_dot = omega (xi - p) for the centre of pressure p. Given the reference's CoP p_ref (the centre
of its stance soles, from the contact schedule), the only bounded DCM trajectory is the
backward integral xi(t) = int_t^inf omega exp(-omega (s - t)) p_ref(s) ds, computed here exactly
for a piecewise-constant p_ref. It previews the footsteps: before a walk starts the DCM already
moves toward the first steps (the robot leans into the walk), and it is continuous where the
captured motion is not (a clip that starts mid-stride at 1 m/s after a standing blend-in).

Tracking it with e = xi - xi_ref, e_dot = -k omega e, needs the CoP p = p_ref + (1 + k) e
(``dcm_cop``), which the controller clamps into the actual support polygon.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

GRAVITY = 9.81   # m/s^2, the G1 model's (WBCPolicy refuses a model with another)
MIN_COM_HEIGHT = 0.3   # m, floor of the pendulum length (omega stays finite in a deep squat)


def omega_of(com_height: np.ndarray | float) -> np.ndarray | float:
    """1/s, the LIPM's natural frequency sqrt(g / z) for a CoM ``com_height`` m above the CoP
    (a float gives a float, at a tenth of numpy's per-call cost)."""
    if isinstance(com_height, float):
        return math.sqrt(GRAVITY / max(com_height, MIN_COM_HEIGHT))
    return np.sqrt(GRAVITY / np.maximum(com_height, MIN_COM_HEIGHT))


def reference_cop(contact: np.ndarray, sole_centre: np.ndarray, com_xy: np.ndarray) -> np.ndarray:
    """(T, 2) m, the reference's centre of pressure: the mean of its stance sole centres, the CoM's
    ground projection in flight.

    Args:
        contact: (T, 2) bool schedule; sole_centre: (T, 2, 2) m, xy of each sole's centre;
        com_xy: (T, 2) m, reference CoM, world frame.
    """
    n = contact.sum(axis=1, keepdims=True)
    mean = (sole_centre * contact[..., None]).sum(axis=1) / np.maximum(n, 1)
    return np.where(n > 0, mean, com_xy)


def reference_dcm(cop: np.ndarray, omega: np.ndarray, fps: float) -> np.ndarray:
    """(T, 2) m, the bounded DCM trajectory of the CoP ``cop`` (T, 2) m held over each frame,
    ``omega`` (T,) 1/s per frame; it ends on the last CoP (the clip ends standing)."""
    t = cop.shape[0]
    xi = np.zeros_like(cop)
    if t == 0:
        return xi
    xi[-1] = cop[-1]
    decay = np.exp(-omega / fps)
    for k in range(t - 2, -1, -1):
        xi[k] = cop[k] + (xi[k + 1] - cop[k]) * decay[k]
    return xi


def dcm_cop(cop_ref: np.ndarray, xi: np.ndarray, xi_ref: np.ndarray, gain: float) -> np.ndarray:
    """(2,) m, the CoP that drives the DCM error ``xi - xi_ref`` to zero at rate ``gain`` omega,
    given the reference CoP ``cop_ref`` of the same instant (all world xy, m)."""
    return cop_ref + (1.0 + gain) * (xi - xi_ref)


def predicted_dcm(xi: np.ndarray, pivot: np.ndarray, omega: float, seconds: float) -> np.ndarray:
    """(2,) m, the DCM ``seconds`` ahead if the CoP stays at ``pivot`` (LIPM), world xy."""
    return pivot + (xi - pivot) * np.exp(omega * max(seconds, 0.0))


def preview_dcm(cop: np.ndarray, omega: float, fps: float) -> np.ndarray:
    """(..., H, 2) m, the DCM over a preview window of planned CoPs ``cop`` (..., H, 2) m (one
    per frame, held over it; the window ends standing on its last CoP), ``omega`` 1/s constant
    over it."""
    decay = float(np.exp(-omega / fps))
    rev = cop[..., ::-1, :]
    # xi_j = (1 - a) p_j + a xi_{j+1}: a first-order filter run backwards from xi_H = p_H.
    return lfilter([1.0 - decay], [1.0, -decay], rev, axis=-2,
                   zi=decay * rev[..., :1, :])[0][..., ::-1, :]


def dcm_at(cop: np.ndarray, omega: float, fps: float, j: int) -> np.ndarray:
    """(..., 2) m, frame ``j`` of ``preview_dcm(cop, omega, fps)`` (``cop`` (..., H, 2) m), as
    one weighted sum: xi_j = sum_{i=j}^{H-2} (1 - a) a^(i-j) p_i + a^(H-1-j) p_{H-1},
    a = exp(-omega / fps)."""
    h = cop.shape[-2]
    j = min(max(int(j), 0), h - 1)
    power = float(np.exp(-omega / fps)) ** np.arange(h - j)
    weight = (1.0 - power[1] if h - j > 1 else 0.0) * power
    weight[-1] = power[-1]
    return weight @ cop[..., j:, :]


def foothold_frames(phase: np.ndarray, footholds: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the centre of the stance feet's footholds and each foot's share of it.

    Args:
        phase: (T, 2) int, contact phase of each foot per frame (-1 in swing).
        footholds: per foot (P_s, 2) m, the reference's footholds.

    Returns:
        centre: (T, 2) m, mean of the footholds of the feet in contact (0 in flight);
        share: (T, 2), 1 / (number of feet in contact) for a foot in contact, else 0.
    """
    on = phase >= 0
    count = on.sum(axis=1, keepdims=True)
    share = on / np.maximum(count, 1)
    base = np.stack([footholds[s][np.clip(phase[:, s], 0, len(footholds[s]) - 1)]
                     for s in (0, 1)], axis=1)                             # (T, 2 feet, 2)
    return (share[..., None] * base).sum(axis=1), share


def planned_cop(centre: np.ndarray, share: np.ndarray, later: np.ndarray, offset: np.ndarray,
                yaw: float, keep_forward: float, keep_lateral: float,
                com_xy: np.ndarray) -> np.ndarray:
    """(K, H, 2) m, the CoP planned over a window of H frames for each of K offsets: the centre
    of the stance feet's footholds, each moved by its foot's offset, the CoM's ground projection
    in flight.

    Args:
        centre, share: (H, 2) m and (H, 2), ``foothold_frames`` over the window.
        later: (H, 2) int, per foot how many phases after the one it is in or lands in next
            (now) the window frame's phase is (0 for the current or next one).
        offset: (K, 2, 2) m, per plan and foot its offset from the reference's foothold (a
            stance foot's actual one, a swing foot's planned correction).
        yaw: rad, the reference's heading now; keep_forward, keep_lateral: fraction of an offset
            (along / across the heading) kept per later phase: the plan leads back onto the
            reference's path, and the DCM error it then shows lengthens or shortens the steps.
        com_xy: (H, 2) m, the reference CoM over the window.
    """
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    lat = np.array([-fwd[1], fwd[0]])
    along = (share * keep_forward ** later) @ (offset @ fwd).T              # (H, K)
    across = (share * keep_lateral ** later) @ (offset @ lat).T
    cop = centre + along.T[..., None] * fwd + across.T[..., None] * lat     # (K, H, 2)
    flight = share[:, 0] + share[:, 1] == 0.0
    if flight.any():
        cop[:, flight] = com_xy[flight] + offset.mean(axis=1)[:, None, :]
    return cop
