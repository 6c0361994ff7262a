"""The observation vectors of holosoma's G1 policies: terms, sizes, scales and their order.

holosoma concatenates an observation group's terms in **alphabetical order of the term names**
(not in the order its configuration lists them), each multiplied by its scale, with a history
of one frame (no stacking). Joint terms are in the policy's joint order. The layouts
(holosoma-inference 0.1.3, ``config_values/observation.py``):

- locomotion (100): actions 29, base_ang_vel 3 (x 0.25), command_ang_vel 1, command_lin_vel 2,
  cos_phase 2, dof_pos 29 (q - default), dof_vel 29 (x 0.05), projected_gravity 3, sin_phase 2.
- tracker (154): actions 29, base_ang_vel 3, dof_pos 29 (q - default), dof_vel 29,
  motion_command 58 (reference joint positions then velocities), motion_ref_ori_b 6.

``actions`` is the previous raw (unscaled) network output; base_ang_vel is the pelvis gyro and
projected_gravity the world -z in the pelvis frame, both in the pelvis (IMU) frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from s3.policies.base import PolicyError


@dataclass(frozen=True)
class ObsTerm:
    """One term: ``name``, ``size`` (values per robot) and ``scale`` applied before concatenation."""

    name: str
    size: int
    scale: float = 1.0


@dataclass(frozen=True)
class ObsLayout:
    """An observation group; ``terms`` are kept in holosoma's (alphabetical) order."""

    terms: tuple[ObsTerm, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "terms", tuple(sorted(self.terms, key=lambda t: t.name)))

    @property
    def size(self) -> int:
        return sum(t.size for t in self.terms)

    def slices(self) -> dict[str, slice]:
        """Where each term lies in the vector."""
        out, start = {}, 0
        for t in self.terms:
            out[t.name] = slice(start, start + t.size)
            start += t.size
        return out

    def assemble(self, values: dict[str, np.ndarray], clip: float) -> np.ndarray:
        """(B, size) float32: every term's (B, size) values times its scale, concatenated in
        order and clipped to +-``clip``; raises PolicyError naming a missing or mis-sized term."""
        parts = []
        for t in self.terms:
            if t.name not in values:
                raise PolicyError(f"observation term {t.name!r} is missing")
            v = np.asarray(values[t.name], dtype=float)
            if v.ndim != 2 or v.shape[1] != t.size:
                raise PolicyError(f"observation term {t.name!r} has shape {v.shape}, "
                                  f"expected (B, {t.size})")
            parts.append(v * t.scale)
        return np.clip(np.concatenate(parts, axis=1), -clip, clip).astype(np.float32)


LOCO_LAYOUT = ObsLayout((
    ObsTerm("base_ang_vel", 3, 0.25), ObsTerm("projected_gravity", 3),
    ObsTerm("command_lin_vel", 2), ObsTerm("command_ang_vel", 1), ObsTerm("dof_pos", 29),
    ObsTerm("dof_vel", 29, 0.05), ObsTerm("actions", 29), ObsTerm("sin_phase", 2),
    ObsTerm("cos_phase", 2)))
"""The locomotion policies' 100-d ``actor_obs``."""

TRACKER_LAYOUT = ObsLayout((
    ObsTerm("motion_command", 58), ObsTerm("motion_ref_ori_b", 6), ObsTerm("base_ang_vel", 3),
    ObsTerm("dof_pos", 29), ObsTerm("dof_vel", 29), ObsTerm("actions", 29)))
"""The tracker's 154-d ``obs``."""


def projected_gravity(base_quat: np.ndarray) -> np.ndarray:
    """(B, 3) unit world -z in the pelvis frame, of (B, 4) w, x, y, z pelvis orientations."""
    return Rotation.from_quat(base_quat, scalar_first=True).inv().apply([0.0, 0.0, -1.0])


def relative_orientation_6d(robot_quat: np.ndarray, ref_quat: np.ndarray) -> np.ndarray:
    """(B, 6): the reference body's orientation in the robot body's frame, as the first two
    columns of its rotation matrix written row by row (m00, m01, m10, m11, m20, m21).
    ``robot_quat``, ``ref_quat``: (B, 4) w, x, y, z world orientations of the same body."""
    rel = (Rotation.from_quat(robot_quat, scalar_first=True).inv()
           * Rotation.from_quat(ref_quat, scalar_first=True)).as_matrix()
    return rel[:, :, :2].reshape(-1, 6)


def gait_phase_step(phase: np.ndarray, standing: np.ndarray, moving: np.ndarray,
                    dt: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """One 50 Hz update of the locomotion policies' foot phases (B, 2) rad (left, right).

    The phase advances by 2 pi dt / period, wrapped to [-pi, pi). A robot not asked to move
    (``moving`` False) holds both feet at pi (standing); one that starts to move from standing
    restarts at (0, pi). ``standing`` (B,) bool is the previous tick's state; returns the new
    phases and standing flags."""
    nxt = np.fmod(phase + 2.0 * np.pi * dt / period + np.pi, 2.0 * np.pi) - np.pi
    restart = moving & standing
    nxt[~moving] = np.pi
    nxt[restart] = (0.0, np.pi)
    return nxt, ~moving
