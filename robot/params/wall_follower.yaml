# The paper's wall follower: velocities and thresholds (robot/controller.py documents the
# behaviours). Thresholds are fractions of the tracked sonar's max range R.
fast_linear: 0.4          # m/s: band (c), out of range (f), and the search's top speed
low_linear: 0.2           # m/s: close (b) and far (d)
angular: 0.6              # rad/s: the magnitude of every turn
search_start_linear: 0.1  # m/s: the first search velocity
search_acceleration: 0.1  # m/s^2: how fast the search speeds up to fast_linear
lost_after: 12.0          # s out of range before the wall is given up (back to searching)
min_limit: 0.125          # R/8
min_range: 0.25           # R/4
max_range: 0.5            # R/2
max_limit: 0.875          # 7R/8
