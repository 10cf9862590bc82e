# The default wallsim robot: a 0.2 m disc with two sonars, left and right.
# Units: metres, radians, seconds, Hz (REP-103: x forward, y left, yaw counter-clockwise).
# The sonars are STDR's standard_sonar (cone 0.5236 rad, 0.3-3.0 m, 10 Hz), mounted on the
# rim and turned 45 degrees forward of each side: of the mountings measured (90, 75, 60, 45,
# 30 degrees from the heading) it kept the paper's controller closest to the wall's band
# with no collision on both D maps (robot/README.md has the figures).
name: default
radius: 0.2
limits:
  linear: 0.5      # m/s
  angular: 1.5     # rad/s
noise:
  linear: 0.0      # std of applied velocity, as a fraction of the command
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
