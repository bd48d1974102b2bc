# Progress of an optimisation run, published while it runs.

string STATE_RUNNING=running
string STATE_SUCCEEDED=succeeded
string STATE_FAILED=failed

std_msgs/Header header
string run_id
string state                # one of the STATE_* constants
uint32 iteration            # search iterations (batches) so far
uint32 evaluations          # designs evaluated so far
float64[3] best_links       # [m] best feasible design so far (a1, a2, a3)
float64 best_objective      # value of the run's objective at best_links
string message              # human-readable progress or failure reason
