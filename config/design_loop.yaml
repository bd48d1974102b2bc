# Parameters of the design loop's nodes (a paper-like case: a 1 m circumferential path in
# the plane of joint 2, no gravity). Names match `ros2 param list`.
/**/trajectory_node:
  ros__parameters:
    start: [1.5, 0.0, 1.0]
    goal: [1.5, 1.0, 1.0]
    profile: triangular
    duration: 1.0
    samples: 101
    a1: 1.0
/**/optimizer_node:
  ros__parameters:
    method: global
    objective: effort
    a1: 1.0
    gravity: 0.0
    margin: 0.0
    timeout: 5.0
    retries: 3
