"""The wire: topic names and QoS, the CDR codec of the loop's high-rate messages, and every
conversion between messages and the core's values, one module per message family.

``names`` is ROS-free (the CLI uses it); the other modules import the message types.
"""
