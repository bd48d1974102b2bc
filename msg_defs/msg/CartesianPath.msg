# A whole straight-line task path of the arm's end point, sampled at N instants.
# One message carries the whole trajectory, not one sample.
# Frame: header.frame_id (the arm's base frame; z0 is joint 1's axis). SI units.
# Arrays of 3-vectors are flattened row-major: [x0, y0, z0, x1, y1, z1, ...] (length 3*N).

string PROFILE_TRIANGULAR=triangular
string PROFILE_TRAPEZOIDAL=trapezoidal

std_msgs/Header header      # stamp: when the path was generated
string path_id              # unique id; changes whenever the path changes
string profile              # PROFILE_TRIANGULAR or PROFILE_TRAPEZOIDAL
geometry_msgs/Point start   # [m] start point of the end point
geometry_msgs/Point goal    # [m] goal point of the end point
float64 duration            # [s] task time T
float64 peak_speed          # [m/s] highest speed along the line
float64 acceleration        # [m/s^2] magnitude of the acceleration phases
float64[] times             # [s] N sample times, 0 .. T, equal intervals
float64[] positions         # [m] 3*N end-point positions
float64[] velocities        # [m/s] 3*N end-point velocities
float64[] accelerations     # [m/s^2] 3*N end-point accelerations
