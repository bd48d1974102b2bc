# A whole straight-line task path of the arm's end point, sampled at N instants.
# One message carries the whole trajectory, not one sample.
# Frame: header.frame_id (the arm's base frame; z0 is joint 1's axis). SI units.
# Arrays of 3-vectors are flattened row-major: [x0, y0, z0, x1, y1, z1, ...] (3 per row).
# Rows: one per instant, except at a knot of the profile (an instant where the
# acceleration jumps, e.g. T/2 of a triangular profile), which has two rows with the same
# time: the same position and velocity, the left and then the right acceleration. So
# times are non-decreasing, a repeated time is a knot, and N instants give N + K rows.
# Limits: at most 100000 rows; path_id and profile at most 64 characters.

string PROFILE_TRIANGULAR=triangular
string PROFILE_TRAPEZOIDAL=trapezoidal

std_msgs/Header header      # stamp: when the path was generated
string path_id              # unique id (letters, digits, '_', '-', '.'); changes with the path
string profile              # PROFILE_TRIANGULAR, PROFILE_TRAPEZOIDAL, or '' (sampled elsewhere)
geometry_msgs/Point start   # [m] start point of the end point
geometry_msgs/Point goal    # [m] goal point of the end point
float64 duration            # [s] task time T
float64 peak_speed          # [m/s] highest speed along the line
float64 acceleration        # [m/s^2] magnitude of the acceleration phases
float64[] times             # [s] one per row, from 0, non-decreasing (knots repeated)
float64[] positions         # [m] 3 per row: end-point positions
float64[] velocities        # [m/s] 3 per row: end-point velocities
float64[] accelerations     # [m/s^2] 3 per row: end-point accelerations
