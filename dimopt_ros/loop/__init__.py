"""The design loop over ROS: a run's configuration, the handshake with the dynamics nodes,
the search's evaluator over the graph, and one run of the optimiser (its session)."""
