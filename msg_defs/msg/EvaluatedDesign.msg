# One design evaluated during a search (an entry of OptimizationResult.history).

float64[3] links            # [m] a1, a2, a3
float64 objective           # objective value; 0 when infeasible
bool feasible
string stage                # search stage: grid, refine, slsqp, dfp, scale, final
