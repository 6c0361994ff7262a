# The verdict of one simulated rollout of a RobotReference under a tracking policy.
uint8 GATE_PASS = 0
uint8 GATE_CAUTION = 1
uint8 GATE_REJECT = 2

std_msgs/Header header
string request_id
uint32 candidate_index
string retargeter
string verifier_id         # which verifier node computed it
string policy              # policy name, e.g. "sonic", "wbc", "pd"
bool policy_is_deployment  # false: this policy is not the one the bridge runs
string error               # non-empty: the rollout itself failed (then the verdict fields are void)
string reference_hash      # sha256 of the verified reference (s3.robot_reference.reference_hash)
uint32 num_candidates      # N of the request, as the reference reported it
uint32 num_retargeters     # retargeters per candidate, as the reference reported it
float32[] risk_features    # the reference's kinematic risk features (see RobotReference)

uint8 gate                 # GATE_PASS / GATE_CAUTION / GATE_REJECT
bool upright               # not fallen
bool tracked
string fallen_reason       # empty if upright, e.g. "pelvis below 0.25 m"
string failed_part         # "", "blend_in", "clip" or "blend_out"
float32 time_of_fall       # [s] from the rollout start; negative if it did not fall
float32 tracking_error     # e: mean absolute joint error over joints and clip frames [rad]
float32 min_pelvis_height  # [m]
float32 max_tilt           # [rad] of the pelvis up-axis from vertical
float32 max_joint_rate     # [rad/s] largest reference joint speed in the clip (the gate uses it)
float32 max_joint_rate_rollout  # [rad/s] largest simulated joint speed
float32 start_deviation    # [rad] L2 norm of the reference's first clip frame minus the standing pose
bool above_export_floor    # the simulated pelvis stayed above 0.5 m throughout
float32 compute_time       # [s] CPU seconds of the rollout

# Base tracking (not part of the paper's criteria; see s3.criteria, the strict criterion)
float32 base_error_mean    # [m] horizontal pelvis error, mean over the clip frames
float32 base_error_max     # [m] horizontal pelvis error, max over every simulated frame
float32 heading_error_max  # [rad] largest heading (yaw) error
float32 travel_asked       # [m] horizontal pelvis path length of the reference's clip
float32 travel_achieved    # [m] the same of the rollout
bool tracked_strict        # tracked, and the base within the strict bounds
uint8 gate_strict          # the gate under the strict criterion (REJECT unless tracked_strict)
float32 reference_lag      # [s] the policy's own reference clock behind the rollout's at its end
bool lag_bound_hit         # the rollout stopped at its bound with that clock still behind

# Optional achieved trajectory (empty when not requested), at fps, T frames.
float32 fps
uint32 num_frames
# Joint angles, shape (T, 29) flattened row-major. [rad]
float32[] achieved_joint_positions
# Pelvis position, shape (T, 3) flattened row-major. [m]
float32[] achieved_base_position
# Pelvis orientation w, x, y, z, shape (T, 4) flattened row-major.
float32[] achieved_base_orientation
