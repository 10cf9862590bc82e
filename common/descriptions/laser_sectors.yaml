# The default robot with a laser instead of its sonars: a 181-ray, 180-degree front laser
# whose two sectors read as the default robot's two sonars would (45 degrees either side,
# 30-degree cones, 0.3-3 m). The paper's controller follows walls with it unchanged: it
# sees "left" and "right" (robot/laser_sectors.py). docs/results.md measures it.
name: laser_sectors
radius: 0.2
limits:
  linear: 0.5      # m/s
  angular: 1.5     # rad/s
noise:
  linear: 0.0
  angular: 0.0
sensors: []
lasers:
  - name: front
    pose: {x: 0.0, y: 0.0, theta: 0.0}
    min_angle: -1.5708   # rad
    max_angle: 1.5708
    min_range: 0.3       # m
    max_range: 3.0
    rays: 181
    rate: 10.0           # Hz
    sectors:
      - {name: left, angle: 0.7854, field_of_view: 0.5236}
      - {name: right, angle: -0.7854, field_of_view: 0.5236}
