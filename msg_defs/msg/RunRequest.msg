# A request to the optimiser node to start one run with these settings.
# Zero or empty fields take the optimiser node's parameter values.

std_msgs/Header header
string run_id               # empty: the optimiser makes one
string path_id              # run on this path (waits for it); empty = the latest path
string method               # dfp, slsqp or global
string objective_name       # effort (U), peak, rms or energy
float64 a1                  # [m] fixed length of link 1
float64 gravity             # [m/s^2] along -z0; negative = use the parameter
string elbow                # 'up' or 'down'
float64 margin              # fraction of reach kept clear; negative = use the parameter
int64 seed
