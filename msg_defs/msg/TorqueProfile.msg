# The answer of an inverse-dynamics node to one DesignCandidate: the joint torques of one
# design along one whole path (one row per row of the path, knots included).
# Arrays of per-row 3-vectors are flattened row-major (3 per row); torque_jacobian is
# row-major rows x 3 x 3 with element [k, i, j] = d tau_i / d a_j at row k [N m / m].
#
# What an evaluator of another stack must fill: run_id, candidate_id, path_id (copied
# from the candidate), evaluator (its own fully qualified node name: answers are taken
# only from the node a candidate was addressed to), link_lengths (copied), feasible and
# reason, and when feasible: torques (3 per row of the path); velocities too when the
# candidate's objective is energy. Optional: gradient (without it the optimiser searches
# derivative-free), torque_jacobian when want_jacobians (needed for torque limits),
# objective and peak_torque (the optimiser recomputes both from the torques).

std_msgs/Header header      # stamp: the instant its joint-state stream starts from
string run_id               # copied from the candidate
uint32 candidate_id         # copied from the candidate
string path_id              # the path that was evaluated
string evaluator            # fully qualified name of the node that computed this
float64[3] link_lengths     # [m] a1, a2, a3 as evaluated
float64[] times             # [s] the path's times (only when want_motion)
float64[] positions         # [rad] 3 per row: theta1..3 (only when want_motion)
float64[] velocities        # [rad/s] 3 per row (want_motion, or the objective is energy)
float64[] accelerations     # [rad/s^2] 3 per row (only when want_motion)
float64[] torques           # [N m] 3 per row: tau1..3
float64[] torque_jacobian   # [N m / m] 9 per row, only when want_jacobians
float64 objective           # the candidate's objective on this path
float64[] gradient          # d objective / d (a1, a2, a3): 3 values, only when want_gradient
float64[3] peak_torque      # [N m] max |tau_i| over the path
bool feasible               # false: the design cannot follow the path, see reason
string reason               # why the design is infeasible or the candidate malformed
