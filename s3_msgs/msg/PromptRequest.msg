# A text prompt to turn into a G1 motion. Published on /s3/prompt (or sent as the goal of the
# /s3/execute action). Every request ends in exactly one terminal RequestStatus.
std_msgs/Header header
string request_id          # unique id; empty: the receiver assigns one and reports it in status
string text                # the prompt, 1..500 characters
int32 num_candidates       # N candidates to sample, 1..max; 0 (unset): the generator's default
int64 seed                 # base seed; candidate i uses seed + i
bool execute               # false: sample, simulate and select only (dry run)
Option[] options           # e.g. key "generator": the backend for this request
