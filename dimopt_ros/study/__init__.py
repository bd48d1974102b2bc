"""Design studies: families of optimisations (sweeps of the paper's presets, or of a task
file's parameters over a grid), the Pareto front of the objective against the links'
mass, verdicts on the paper's conclusions, plots and an HTML report. ROS-free but for the
graph sweep (:mod:`.graph_sweep`)."""
