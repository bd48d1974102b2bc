# A request to the optimiser node to start one run (the topic form of the Optimize
# action, without feedback or cancel). Every request is answered on dimopt/result (and
# dimopt/status), also when it is refused.

std_msgs/Header header
string run_id               # empty: the optimiser makes one (letters, digits, '_', '-', '.')
string[] path_ids           # paths on dimopt/path; empty = the trajectory node's current path
float64[] weights           # one weight > 0 per path id; empty = all 1
RunSettings settings        # unset fields take the optimiser node's parameters
