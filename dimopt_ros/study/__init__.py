"""Design studies: families of optimisations (sweeps), verdicts on the paper's
conclusions, plots and an HTML report. ROS-free."""
