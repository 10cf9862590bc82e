# The extended wall follower: the paper's behaviours and velocities, plus every layer beyond
# the paper switched on (robot/beyond.py; robot/README.md has what each does, and
# docs/results.md the measurements). Each layer can be switched off on its own here.
# Obstacles and other robots are seen ahead only with a sonar that looks ahead:
#   wallsim robot --params robot/params/wall_follower_extended.yaml \
#       --description common/descriptions/front_sonar.yaml
fast_linear: 0.4
low_linear: 0.3
angular: 0.6
far_angular: 0.1
corner_angular: 0.3
search_start_linear: 0.1
search_acceleration: 0.1
lost_after: 12.0
min_limit_fraction: 0.125
min_range_fraction: 0.25
max_range_fraction: 0.5
max_limit_fraction: 0.875
guard: true               # the untracked sonar may stop a bump
avoid: true               # go round an obstacle seen ahead, back to the wall
avoid_distance: 1.0
check_sensors: true       # a silent or stuck sonar is dead: follow with a healthy one
dead_after: 1.0
stuck_turn: 0.5
filter: true              # the median of each sonar's last three readings
follow: any               # --follow outer|inner|left|right overrides it
classify_turn: 2.5
leave_outer_turn: 5.0
cross_distance: 8.0
hold_wall: true           # follow: any: keep to the kind (outer/inner) of the first wall classified
hold_judge: 1.0           # m along the other kind before it is left for the kind held
look_round: true          # the start, no wall within maxLimit: turn round once for one
corner: true              # a tight swing round the corners of a small wall
corner_linear: 0.4
corner_angular_tight: 0.5
corner_window: 12.0
corner_clear: 1.0         # s: lost from too close (a robot beside it), straight on before the swing
approach: true            # drive to a wall seen at range
give_way: true            # other robots: stop for one close on the right
give_way_distance: 0.9
yield_for: 5.0
meet: true                # other robots head-on: keep right, the one with the wall on its right waits
meet_distance: 1.5
meet_margin: 0.15
