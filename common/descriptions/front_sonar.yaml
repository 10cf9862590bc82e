# The default robot (common/descriptions/default.yaml) with a third sonar looking straight
# ahead. The default robot's two sonars leave the 60 degrees ahead of it blind: a 0.6 m box
# or another robot dead ahead is invisible until it touches. The wall follower never tracks
# a sonar that looks ahead; with `avoid: true` (robot/params/wall_follower_extended.yaml)
# it steers round what that sonar sees (robot/README.md).
name: front_sonar
radius: 0.2
limits:
  linear: 0.5      # m/s
  angular: 1.5     # rad/s
noise:
  linear: 0.0
  angular: 0.0
sensors:
  - name: left
    pose: {x: 0.1414, y: 0.1414, theta: 0.7854}
    field_of_view: 0.5236
    min_range: 0.3
    max_range: 3.0
    rate: 10.0
    noise_std: 0.0
  - name: right
    pose: {x: 0.1414, y: -0.1414, theta: -0.7854}
    field_of_view: 0.5236
    min_range: 0.3
    max_range: 3.0
    rate: 10.0
    noise_std: 0.0
  - name: front
    pose: {x: 0.2, y: 0.0, theta: 0.0}
    field_of_view: 0.5236
    min_range: 0.3
    max_range: 3.0
    rate: 10.0
    noise_std: 0.0
