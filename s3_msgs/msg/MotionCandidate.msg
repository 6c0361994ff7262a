# One generated human motion: HumanML3D's 22 SMPL joints, metres, Z-up, subject facing +X at the
# first frame, grounded (lowest foot point of frame 0 on z = 0).
std_msgs/Header header
string request_id
string prompt
uint32 candidate_index     # 0 .. num_candidates-1
uint32 num_candidates
string generator           # backend name, e.g. "procedural", "momask", "file"
int64 seed                 # the seed this candidate was sampled with (base_seed + index)
string note                # backend remark, e.g. which primitive an unknown word mapped to
float32 fps                # frames per second (20 for HumanML3D)
uint32 num_frames          # T
uint32 num_joints          # J (22)
# Joint positions, shape (T, J, 3) flattened row-major: index = (t * J + j) * 3 + axis. [m]
float32[] joint_positions
float32 compute_time       # [s] spent generating this candidate
