# The joint motion and joint torques of one design along one whole path: the answer of
# an inverse-dynamics node to one DesignCandidate. Arrays of per-sample 3-vectors are
# flattened row-major (length 3*N); torque_jacobian is row-major N x 3 x 3 with element
# [k, i, j] = d tau_i / d a_j at sample k [N m / m], empty unless requested;
# velocity_jacobian likewise holds d qd_i / d a_j.

std_msgs/Header header
string run_id               # copied from the candidate
uint32 candidate_id         # copied from the candidate
string path_id              # the path that was evaluated
string evaluator            # fully qualified name of the node that computed this
float64[3] link_lengths     # [m] a1, a2, a3 as evaluated
float64[] times             # [s] N sample times
float64[] positions         # [rad] 3*N joint angles theta1..3
float64[] velocities        # [rad/s] 3*N joint velocities
float64[] accelerations     # [rad/s^2] 3*N joint accelerations
float64[] torques           # [N m] 3*N joint torques tau1..3
float64[] torque_jacobian   # [N m / m] 9*N, see above
float64[] velocity_jacobian # [rad/s / m] 9*N, d qd_i / d a_j like torque_jacobian
float64 objective           # [N^2 m^2 s] U = integral of (tau1^2 + tau2^2 + tau3^2) dt
bool feasible               # false: the design cannot follow the path, see reason
string reason               # why the design is infeasible or the candidate malformed
