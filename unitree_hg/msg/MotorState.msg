# State of one G1 motor (Unitree unitree_hg, field layout unchanged).
uint8 mode
float32 q              # position [rad]
float32 dq             # velocity [rad/s]
float32 ddq            # acceleration [rad/s^2]
float32 tau_est        # estimated torque [Nm]
int16[2] temperature   # [deg C]
float32 vol            # [V]
uint32[2] sensor
uint32 motorstate      # error/status code, 0 = ok
uint32[4] reserve
