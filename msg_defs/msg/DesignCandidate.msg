# One arm design to be evaluated on a path: a request to an inverse-dynamics node.
# The 3R arm: joint 1 about the vertical z0 axis, link 1 (a1) along z0; joints 2 and 3
# horizontal; links 2 (a2) and 3 (a3) in the vertical plane chosen by joint 1.
# Links are uniform solid cylinders, centre of mass at mid-length.

std_msgs/Header header
string run_id               # the optimisation run this candidate belongs to
uint32 candidate_id         # unique within the run
string path_id              # path to evaluate on; empty = the latest path received
string evaluator            # fully qualified node name that should answer; empty = any
float64[3] link_lengths     # [m] a1, a2, a3
float64 mass_per_length     # [kg/m] linear density of every link
float64 radius              # [m] radius of every link's cylinder
float64 gravity             # [m/s^2] magnitude of gravity along -z0; 0 = off
string elbow                # 'up' or 'down' (inverse-kinematics branch)
bool want_gradient          # also return d(torque)/d(link lengths)
