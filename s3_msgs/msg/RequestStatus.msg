# Progress and end of a request. Each request ends in exactly one terminal state
# (DONE, FAILED, CANCELLED).
uint8 ACCEPTED = 0
uint8 GENERATING = 1
uint8 RETARGETING = 2
uint8 VERIFYING = 3
uint8 SELECTING = 4
uint8 EXECUTING = 5
uint8 DONE = 10
uint8 FAILED = 11
uint8 CANCELLED = 12
# Not terminal: one candidate (candidate_index) was dropped with the reason in message; the
# other candidates of the request go on.
uint8 CANDIDATE_FAILED = 20

std_msgs/Header header
string request_id
uint8 state
string node                # the node that reports
int32 candidate_index      # the candidate this is about, -1 for the whole request
string message             # human-readable detail; for FAILED, the reason
float32 progress           # 0..1 of the request
