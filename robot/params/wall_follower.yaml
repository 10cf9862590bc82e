# The paper's wall follower: velocities and thresholds (robot/controller.py documents the
# behaviours, robot/README.md the measurements behind these defaults).
# Thresholds are fractions of the tracked sonar's max range R.
fast_linear: 0.4          # m/s: band (c), out of range (f), and the search's top speed
low_linear: 0.3           # m/s: close (b) and far (d)
angular: 0.6              # rad/s: the turns in too_close (a), close (b) and too_far (e)
far_angular: 0.1          # rad/s: the gentle turn towards the wall in far (d)
corner_angular: 0.3       # rad/s: the swing round a corner when out of range (f)
search_start_linear: 0.1  # m/s: the first search velocity
search_acceleration: 0.1  # m/s^2: how fast the search speeds up to fast_linear
lost_after: 12.0          # s too far / out of range on end before the wall is given up
min_limit_fraction: 0.125 # R/8
min_range_fraction: 0.25  # R/4
max_range_fraction: 0.5   # R/2
max_limit_fraction: 0.875 # 7R/8
guard: false              # beyond the paper: let the untracked sonar stop a bump (true/false)
