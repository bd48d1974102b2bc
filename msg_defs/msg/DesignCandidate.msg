# One arm design to be evaluated on one path: a request to an inverse-dynamics node.
# The 3R arm: joint 1 about the vertical z0 axis, link 1 (a1) along z0; joints 2 and 3
# horizontal; links 2 (a2) and 3 (a3) in the vertical plane chosen by joint 1.
# Links are uniform solid cylinders, centre of mass at mid-length; an optional payload
# (a point mass with an inertia about its centre) sits at the tool point, the end of link 3.
# The answer is one TorqueProfile (see there for what it must hold).

std_msgs/Header header
string run_id               # the optimisation run this candidate belongs to
uint32 candidate_id         # unique within the run
string path_id              # the path to evaluate on (as published on dimopt/path)
string path_digest          # digest of that path's arrays (see the dynamics node); '' = any
string evaluator            # fully qualified node name that should answer; empty = any
float64[3] link_lengths     # [m] a1, a2, a3
float64 mass_per_length     # [kg/m] linear density of every link
float64 radius              # [m] radius of every link's cylinder
float64 gravity             # [m/s^2] magnitude of gravity along -z0; 0 = off
string elbow                # 'up' or 'down' (inverse-kinematics branch)
float64 payload_mass        # [kg] at the tool point; 0 = none
float64[3] payload_inertia  # [kg m^2] principal moments about its centre, link 3's axes
string objective            # effort, peak, rms or energy: what `objective` and `gradient` are
bool want_gradient          # also return gradient = d objective / d (a1, a2, a3)
bool want_jacobians         # also return torque_jacobian (per sample, for torque limits)
bool want_motion            # also return times, positions, velocities, accelerations
