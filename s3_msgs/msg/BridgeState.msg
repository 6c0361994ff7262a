# The G1 bridge's safety state, published latched (transient local) on every change and at
# 2 Hz. DISARMED: no torque. DAMPING: zero stiffness, joint damping only (e-stop latches it).
# ARMING: slow blend from the measured pose to the default stance (PD, no policy).
# ARMED: holds the default stance under the policy. STREAMING: executes a verified clip.
uint8 DISARMED = 0
uint8 DAMPING = 1
uint8 ARMED = 2
uint8 STREAMING = 3
uint8 ARMING = 4

std_msgs/Header header
uint8 state
string reason              # why the state last changed
bool estop_latched         # damping latched by e-stop or watchdog until disarmed
string robot               # "sim" or "real"
string policy              # the policy the bridge runs
string request_id          # the clip streaming now ('' if none)
float32 lowstate_age       # [s] since the last LowState (-1: none yet)
float32 max_motor_temperature  # [deg C] hottest body-motor sensor in the last LowState; NaN: not reported
float32 supply_voltage     # [V] the body motors' supply (median of their readings); NaN: not reported
uint64 commands_sent
uint32 clips_refused
