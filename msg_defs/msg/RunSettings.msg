# Settings of one run. A field left at its default (UNSET, an empty string or an empty
# array) takes the optimiser node's parameter of the same name. Any other value must be
# valid for that parameter (the run is refused with the reason otherwise; NaN never means
# "unset").

float64 UNSET=-1.0
int64 UNSET_INT=-1

string method               # global, slsqp or dfp
string objective_name       # effort (U), peak, rms or energy
string elbow                # up or down
float64 a1 -1.0             # [m] fixed length of link 1
int8 optimize_a1 -1         # -1 unset, 0 false, 1 true
float64 margin -1.0         # fraction of reach kept clear of the singularities, [0, 0.5)
int64 seed -1               # >= 0
int64 max_evaluations -1    # budget of evaluations; 0 = none
float64 gravity -1.0        # [m/s^2] along -z0, >= 0
float64 mass_per_length -1.0   # [kg/m]
float64 radius -1.0         # [m]
float64 payload_mass -1.0   # [kg] at the tool point, >= 0
float64[] payload_inertia   # [kg m^2] 3 principal moments about its centre
float64[] torque_limits     # [N m] 3 per-joint limits (.inf: none on that joint)
