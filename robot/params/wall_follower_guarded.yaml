# The paper's wall follower with one layer beyond the paper: the untracked sonar may stop a
# bump (see robot/README.md). Use with: wallsim robot --params robot/params/wall_follower_guarded.yaml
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
guard: true
