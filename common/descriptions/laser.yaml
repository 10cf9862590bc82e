# The default robot (common/descriptions/default.yaml: the paper's two sonars) with a laser
# scanner in front, as STDR describes its lasers (minAngle, maxAngle, minRange, maxRange,
# numRays, frequency): 241 rays over 240 degrees, 0.1-4.0 m, 10 Hz. The controller still
# reads only the sonars; the laser is published on P/robots/<id>/scan/front and drawn by the
# viewer (`wallsim demo --description common/descriptions/laser.yaml`).
name: laser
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
lasers:
  - name: front
    pose: {x: 0.1, y: 0.0, theta: 0.0}
    min_angle: -2.0944   # rad
    max_angle: 2.0944
    min_range: 0.1       # m
    max_range: 4.0
    rays: 241
    rate: 10.0           # Hz
