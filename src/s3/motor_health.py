"""What the G1's LowState says of the motors' health, for the operator: the hottest motor and
the supply voltage, or NaN where the robot does not report them.

unitree_hg LowState carries per motor two temperature sensors (int16 deg C) and the voltage the
motor sees (float32 V, the battery's through the power board). A LowState whose body motors
all read exactly 0 deg C and 0 V does not report them: those are the message's zeroed defaults,
what the simulated G1 sends (it models neither heat nor a battery), never a powered motor.
"""

from __future__ import annotations

import numpy as np


def max_motor_temperature(temperature: np.ndarray) -> float:
    """Hottest sensor [deg C] of ``temperature`` (29, 2) deg C; NaN when not reported (all zero
    or none finite)."""
    t = np.asarray(temperature, dtype=np.float64)
    finite = t[np.isfinite(t)]
    if finite.size == 0 or not finite.any():
        return float("nan")
    return float(finite.max())


def supply_voltage(voltage: np.ndarray) -> float:
    """Median [V] of the motors' positive ``voltage`` (29,) V readings (one motor's fault or
    dropout does not move it); NaN when none reports one."""
    v = np.asarray(voltage, dtype=np.float64)
    reported = v[np.isfinite(v) & (v > 0.0)]
    return float(np.median(reported)) if reported.size else float("nan")
