# The answer of an inverse-dynamics node to (some of) the designs of one CandidateBatch:
# D designs along one path of R rows. Per-design values are stacked in candidate order;
# per-row arrays are D x R x 3 (torque_jacobian D x R x 9) row-major, zero for an
# infeasible design, and empty when not asked for (see TorqueProfile for each field).

std_msgs/Header header      # stamp: the instant the designs' joint-state streams start
string run_id               # copied from the batch
string path_id              # the path that was evaluated
string evaluator            # fully qualified name of the node that computed this
uint32 rows                 # R: rows of the path
uint32[] candidate_ids      # D, copied from the batch
float64[] link_lengths      # [m] 3 per design, as evaluated
bool[] feasible             # D: false = the design cannot follow the path, see reasons
string[] reasons            # D: why a design is infeasible ('' if feasible)
float64[] objective         # D: each design's objective on this path (0 if infeasible)
float64[] peak_torque       # [N m] 3 per design: max |tau_i| over the path
float64[] gradient          # 3 per design when asked (d objective / d (a1, a2, a3))
float64[] times             # [s] the path's times, R (only when want_motion)
float64[] positions         # [rad] D x R x 3 (only when want_motion)
float64[] velocities        # [rad/s] D x R x 3 (want_motion, or the objective is energy)
float64[] accelerations     # [rad/s^2] D x R x 3 (only when want_motion)
float64[] torques           # [N m] D x R x 3
float64[] torque_jacobian   # [N m / m] D x R x 9, only when want_jacobians
