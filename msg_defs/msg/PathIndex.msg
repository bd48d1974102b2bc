# The paths the optimiser can run on (latched; republished when it changes). A path
# that came as a nav_msgs/Path on dimopt/path_input is listed with the id it was given.

std_msgs/Header header
string current_path_id      # the trajectory node's current path ('' if none yet)
PathInfo[] paths
