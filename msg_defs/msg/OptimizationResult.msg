# The final result of one optimisation run.

std_msgs/Header header
string run_id
bool success                # true: the search finished and links is a feasible optimum
string message              # convergence message or failure reason
string method               # search method: dfp, slsqp or global
string objective_name       # objective minimised
float64[3] links            # [m] optimum a1, a2, a3
float64 ratio               # a3 / a2 at the optimum
float64 objective           # objective value at the optimum
uint32 evaluations          # designs evaluated
bool converged              # the local method's convergence test passed
float64 gradient_norm       # norm of the objective's gradient at the optimum
float64 far_distance        # [m] farthest path point from joint 2
float64 near_distance       # [m] nearest path point to joint 2
float64 margin              # fraction of reach kept clear of the singularities
int64 seed                  # seed of the search
string[] evaluators         # dynamics nodes that answered
uint32[] evaluator_counts   # evaluations answered by each of evaluators
string settings_json        # every setting of the run, as JSON
EvaluatedDesign[] history   # every design evaluated, in order
string recording            # path of the MCAP file of this run; empty if not recorded
builtin_interfaces/Time started
builtin_interfaces/Time finished
