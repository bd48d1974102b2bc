# One path of a task at the optimum (an entry of OptimizationResult.paths).

string path_id
float64 weight              # its weight w_k in the task's objective
float64 objective           # the objective on this path alone
float64[3] peak_torque      # [N m] max |tau_i| along the path
float64[] torque_margin     # [N m] limit - peak per joint; empty without limits
