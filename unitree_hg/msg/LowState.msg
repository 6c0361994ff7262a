# G1 low-level state (Unitree unitree_hg, field layout unchanged; DDS type
# unitree_hg::msg::dds_::LowState_ on topic rt/lowstate).
uint32[2] version
uint8 mode_pr
uint8 mode_machine
uint32 tick                 # [ms] since boot
IMUState imu_state
MotorState[35] motor_state  # Unitree motor order (== MuJoCo joint order; 29..34 unused)
uint8[40] wireless_remote
uint32[4] reserve
uint32 crc
