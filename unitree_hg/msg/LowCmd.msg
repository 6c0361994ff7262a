# G1 low-level command (Unitree unitree_hg, field layout unchanged; DDS type
# unitree_hg::msg::dds_::LowCmd_ on topic rt/lowcmd).
# motor_cmd[i] drives motor i in Unitree motor order (== MuJoCo joint order; 29..34 unused).
# crc: CRC-32/MPEG-2 over the C-struct packing of this message, see s3.unitree_crc.
uint8 mode_pr          # 0 = PR (series pitch/roll of ankles and waist), 1 = AB (raw motors)
uint8 mode_machine     # copied from LowState.mode_machine (5 = g1_29dof_rev_1_0)
MotorCmd[35] motor_cmd
uint32[4] reserve
uint32 crc
