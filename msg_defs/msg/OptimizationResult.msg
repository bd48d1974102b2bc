# The final result of one optimisation run.

string OUTCOME_SUCCEEDED=succeeded
string OUTCOME_FAILED=failed
string OUTCOME_CANCELLED=cancelled

std_msgs/Header header      # stamp: when the run ended; frame_id: the task's frame
string run_id
bool success                # true: the search finished and links is a feasible optimum
string outcome              # one of the OUTCOME_* constants
string message              # convergence message or failure reason
string method               # search method: global, slsqp or dfp
string objective_name       # objective minimised
float64[3] links            # [m] optimum a1, a2, a3
float64 ratio               # a3 / a2 at the optimum
float64 objective           # objective value at the optimum (weighted over the task)
uint32 evaluations          # designs x paths evaluated
uint32 rounds               # rounds of evaluations (each one batch)
bool converged              # the search's convergence test passed (false: e.g. budget)
float64 gradient_norm       # norm of the objective's gradient at the optimum (NaN: unknown)
string gradient             # how the search had it: exact, or finite differences
float64 far_distance        # [m] farthest path point from joint 2
float64 near_distance       # [m] nearest path point to joint 2
float64 margin              # fraction of reach kept clear of the singularities
float64 clearance           # fraction of reach kept from the fold limit (sampling)
float64[] torque_limits     # [N m] per joint (inf: none); empty without limits
float64[] torque_margin     # [N m] limit - peak over the task, per joint; empty without
int64 seed                  # seed of the search
PathResult[] paths          # every path of the task at the optimum
string[] evaluators         # dynamics nodes that answered
uint32[] evaluator_counts   # evaluations answered by each of evaluators
string settings_json        # every setting of the run (search, material, limits), as JSON
string task_json            # the task: every path's id, end points, timing, weight, as JSON
string urdf                 # the optimum as a URDF (empty if the run failed)
EvaluatedDesign[] history   # every design evaluated, in order
string recording            # path of the MCAP file of this run; empty if not recorded
builtin_interfaces/Time started
builtin_interfaces/Time finished
