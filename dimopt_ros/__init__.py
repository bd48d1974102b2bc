"""dimopt_ros: design-in-the-loop optimisation of 3R arm link lengths over ROS 2."""

__version__ = '0.1.0'
