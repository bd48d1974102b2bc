# Designs to be evaluated on one path by one inverse-dynamics node: a round's
# DesignCandidates for that node and path in one message (see DesignCandidate for the
# arm, the fields and what an answer holds). Answered by one ProfileBatch per batch (or
# several, each of some of its designs, when they would not fit the node's memory bound).
# Sent only to a node that takes dimopt/candidate_batches and publishes
# dimopt/profile_batches (its readiness is pinged by a batch of one design).

std_msgs/Header header
string run_id               # the optimisation run these candidates belong to
uint32[] candidate_ids      # one per design, unique within the run
string path_id              # the path to evaluate on (as published on dimopt/path)
string path_digest          # digest of that path's arrays; '' = any
string evaluator            # fully qualified node name that should answer; empty = any
float64[] link_lengths      # [m] a1, a2, a3 per design: 3 per candidate id
float64 mass_per_length     # [kg/m] linear density of every link
float64 radius              # [m] radius of every link's cylinder
float64 gravity             # [m/s^2] magnitude of gravity along -z0; 0 = off
string elbow                # 'up' or 'down' (inverse-kinematics branch)
float64 payload_mass        # [kg] at the tool point; 0 = none
float64[3] payload_inertia  # [kg m^2] principal moments about its centre, link 3's axes
string objective            # effort, peak, rms or energy
bool want_gradient          # also return the gradients
bool want_jacobians         # also return torque_jacobian (per sample, for torque limits)
bool want_motion            # also return times, positions, velocities, accelerations
