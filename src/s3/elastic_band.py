"""A spring-damper that holds the pelvis, like the gantry band of unitree_mujoco.

Used to settle the robot on the floor for model checks and as a safety harness in simulation.
It acts on the pelvis as an external wrench (``data.xfrc_applied``): a translational spring
toward an anchor point and a rotational spring toward upright with the anchor's yaw.
Switch it off with ``enabled = False`` (it then clears the wrench it applied).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np


@dataclass
class ElasticBand:
    """Spring-damper on a body toward ``anchor`` (m, world frame) and upright orientation.

    Attributes:
        body_id: body it pulls (the pelvis).
        anchor: (3,) m, world position the body is pulled to.
        stiffness: N/m.  damping: N s/m.
        rot_stiffness: N m/rad toward upright (zero yaw change).  rot_damping: N m s/rad.
        enabled: when False, :meth:`apply` clears the wrench and does nothing else.

    The wrench is explicit, so its damping must stay below what the pelvis alone (about 4 kg,
    0.05 kg m^2) can take at 200 Hz: rot_damping 40 N m s/rad diverges within 0.2 s.
    """

    body_id: int
    anchor: np.ndarray
    stiffness: float = 4000.0
    damping: float = 200.0
    rot_stiffness: float = 200.0
    rot_damping: float = 5.0
    enabled: bool = True
    _yaw: float = field(default=0.0, repr=False)

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Set the pelvis wrench for the current state; returns it ((6,) force N, torque N m)."""
        wrench = np.zeros(6)
        if self.enabled:
            pos = data.xpos[self.body_id]
            vel = np.zeros(6)  # [angular; linear] of the body frame, world coordinates
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, self.body_id, vel, 0)
            ang_vel, lin_vel = vel[:3], vel[3:]
            wrench[:3] = self.stiffness * (self.anchor - pos) - self.damping * lin_vel
            rot = data.xmat[self.body_id].reshape(3, 3)
            target = _yaw_matrix(self._yaw)
            # Rotation error as an axis-angle vector (world frame) from current to target.
            err = _log_so3(target @ rot.T)
            wrench[3:] = self.rot_stiffness * err - self.rot_damping * ang_vel
        data.xfrc_applied[self.body_id] = wrench
        return wrench

    def hold_yaw(self, yaw: float) -> None:
        """Set the heading (rad about +Z) the band holds the body at."""
        self._yaw = float(yaw)


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _log_so3(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector (rad) of rotation matrix ``r`` (3, 3)."""
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-9:
        return 0.5 * axis
    return angle / (2.0 * np.sin(angle)) * axis
