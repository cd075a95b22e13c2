# The start or the end of one reaching episode (published by the policy node at both).

uint8 EVENT_START=0
uint8 EVENT_END=1

# How an episode ended (OUTCOME_NONE on EVENT_START).
uint8 OUTCOME_NONE=0
# Every control step ran and the end effector came within the policy's tolerance of the goal.
uint8 OUTCOME_REACHED=1
# Every control step ran (the policy's horizon) and the goal was not within its tolerance.
uint8 OUTCOME_TIMEOUT=2
# Stopped before its last step (by a user, a fault, stale inputs, the start state not reached,
# a policy error, or the episode's wall-time budget): never a result, only a record of why.
uint8 OUTCOME_ABORTED=3

# Episode number, the same at its start and its end.
uint32 id
# EVENT_START or EVENT_END.
uint8 event
# When the event happened (the publisher's clock).
builtin_interfaces/Time stamp
# Reaching goal in frame base, m (z = 0).
geometry_msgs/Point goal
# true: closed loop (the policy sees measured states); false: open loop.
bool closed_loop
# Which policy ran (e.g. a checkpoint name or digest).
string policy_id
# One of OUTCOME_*; OUTCOME_NONE at EVENT_START.
uint8 outcome
# Distance from the end effector to the goal at the end, m (0 at EVENT_START; NaN at
# EVENT_END when no end effector measurement was there to give it).
float64 final_distance
# Why it ended, in words (empty at EVENT_START).
string reason
# Control steps whose command was sent (0 at EVENT_START).
uint32 steps
# Control steps the episode was to run (the policy's horizon, or the excitation plan's length).
uint32 horizon
