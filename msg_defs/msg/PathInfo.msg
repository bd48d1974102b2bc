# One path the optimiser knows (an entry of PathIndex).

string path_id
string source               # trajectory_node, path_input (nav_msgs/Path) or dimopt/path
string frame_id
uint32 rows                 # rows of the path (instants, knots counted twice)
float64 duration            # [s]
geometry_msgs/Point start   # [m]
geometry_msgs/Point goal    # [m]
