# Progress of an optimisation run, published after every round of evaluations.

string STATE_QUEUED=queued
string STATE_RUNNING=running
string STATE_SUCCEEDED=succeeded
string STATE_FAILED=failed
string STATE_CANCELLED=cancelled

std_msgs/Header header      # stamp: the optimiser's clock; frame_id: the task's frame
string run_id
string state                # one of the STATE_* constants
string stage                # search stage: grid, refine, slsqp, dfp, final, ...
uint32 iteration            # rounds (batches of evaluations) so far
uint32 evaluations          # designs x paths evaluated so far (one per design and path)
float64[3] best_links       # [m] best feasible design so far (a1, a2, a3)
float64 best_objective      # value of the run's objective at best_links
string message              # human-readable progress or failure reason
