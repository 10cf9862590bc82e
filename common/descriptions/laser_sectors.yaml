# The default robot with a laser instead of its sonars: a 181-ray, 180-degree laser on the
# front of the body, whose two sectors look where the default robot's two sonars look (45
# degrees either side, 30-degree cones, 0.3-3 m). At the body's centre instead, 0.2 m
# further from the wall than the sonars' mounts, the robot loses the d map's wall far more
# often (37 % success against 100 % over 30 episodes). The paper's controller follows walls with it unchanged: it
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
    pose: {x: 0.2, y: 0.0, theta: 0.0}
    min_angle: -1.5708   # rad
    max_angle: 1.5708
    min_range: 0.3       # m
    max_range: 3.0
    rays: 181
    rate: 10.0           # Hz
    sectors:
      - {name: left, angle: 0.7854, field_of_view: 0.5236}
      - {name: right, angle: -0.7854, field_of_view: 0.5236}
