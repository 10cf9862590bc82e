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
# --- Beyond the paper: every layer off (robot/params/wall_follower_extended.yaml turns them
# on; robot/README.md says what each does and what it costs)
avoid: false              # go round an obstacle seen by a sonar that looks ahead
avoid_distance: 1.0       # m: a return ahead nearer than this is in the way
check_sensors: false      # a sonar silent or stuck is dead: follow with a healthy one
dead_after: 1.0           # s without a reading: the sonar is silent
stuck_turn: 0.5           # rad turned while a sonar repeats one value: it is stuck
filter: false             # the median of each sonar's last three readings
follow: any               # any (the paper: the first wall met), outer, inner, left, right
classify_turn: 2.5        # rad turned round a wall before it is judged outer or inner
leave_outer_turn: 5.0    # rad turned along an outer wall before leaving it (towards its middle)
cross_distance: 8.0       # m: at most this far across, leaving a wall of the wrong kind
hold_wall: false          # follow: any: keep to the kind (outer/inner) of the first wall classified
hold_judge: 1.0           # m along the other kind before it is left for the kind held
look_round: false         # the start, no wall within maxLimit: turn round once for one
corner: false             # a tight swing round the corners of a small wall
corner_linear: 0.4        # m/s, with ...
corner_angular_tight: 0.5 # rad/s: the corner swing (a 0.8 m circle)
corner_window: 12.0       # s: the corner swing, until this long after the wall was seen
corner_clear: 0.0         # s: no swing this soon after the wall was too close (0: off)
approach: false           # drive to a wall seen at range instead of turning on the spot
give_way: false           # other robots: stop for one close on the right (priority to the right)
give_way_distance: 0.9    # m
yield_for: 5.0            # s at most
meet: false               # other robots head-on: keep right, the one with the wall on its right waits
meet_distance: 1.5        # m: a front return nearer than this, closing faster than ...
meet_margin: 0.15         # m/s: ... the robot's own speed by this, is a robot coming
