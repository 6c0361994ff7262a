# Pelvis IMU of the G1 (Unitree unitree_hg, field layout unchanged).
float32[4] quaternion     # w, x, y, z
float32[3] gyroscope      # [rad/s], body frame
float32[3] accelerometer  # [m/s^2], body frame
float32[3] rpy            # roll, pitch, yaw [rad]
int16 temperature
