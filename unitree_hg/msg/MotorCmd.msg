# One joint command of the G1 low-level interface (Unitree unitree_hg, field layout unchanged).
uint8 mode        # 1 = enable (FOC), 0 = disable
float32 q         # target position [rad]
float32 dq        # target velocity [rad/s]
float32 tau       # feed-forward torque [Nm]
float32 kp        # position gain [Nm/rad]
float32 kd        # velocity gain [Nm/(rad/s)]
uint32 reserve
