# The paper's single D: one closed D-shaped wall inside a 12 x 14 m arena (see README.md).
# At least 4 m of free floor between the D and every arena wall, so a robot can follow
# the D from outside or the arena from inside without the other wall in its way.
name: d
arena: {xmin: 0.0, ymin: 0.0, xmax: 12.0, ymax: 14.0}
spawn: {x: 2.25, y: 7.0, theta: 1.5708}
start_region: {x: [1.25, 3.25], y: [2.0, 12.0]}
walls:
  # The D: straight side x = 4.5 from y = 4.0 to 10.0 (the closing edge),
  # half circle centre (4.5, 7.0) radius 3.0, a vertex every 5 degrees from -90 to +90.
  - polygon: [
      [4.5, 4.0], [4.7615, 4.0114], [5.0209, 4.0456], [5.2765, 4.1022],
      [5.5261, 4.1809], [5.7679, 4.2811], [6.0, 4.4019], [6.2207, 4.5425],
      [6.4284, 4.7019], [6.6213, 4.8787], [6.7981, 5.0716], [6.9575, 5.2793],
      [7.0981, 5.5], [7.2189, 5.7321], [7.3191, 5.9739], [7.3978, 6.2235],
      [7.4544, 6.4791], [7.4886, 6.7385], [7.5, 7.0], [7.4886, 7.2615],
      [7.4544, 7.5209], [7.3978, 7.7765], [7.3191, 8.0261], [7.2189, 8.2679],
      [7.0981, 8.5], [6.9575, 8.7207], [6.7981, 8.9284], [6.6213, 9.1213],
      [6.4284, 9.2981], [6.2207, 9.4575], [6.0, 9.5981], [5.7679, 9.7189],
      [5.5261, 9.8191], [5.2765, 9.8978], [5.0209, 9.9544], [4.7615, 9.9886],
      [4.5, 10.0]
    ]
