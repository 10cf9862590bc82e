# Open floor: the D of d.yaml (straight side 6 m, radius 3) in a 20 x 20 m arena, with 7-9 m
# of free floor between it and every arena wall: more than twice the sonar's 3 m range, so a
# robot starting in the middle of the floor sees no wall at all (see README.md).
# Starts: anywhere in the arena (the placement rule keeps the footprint off the walls).
name: open_d
arena: {xmin: 0.0, ymin: 0.0, xmax: 20.0, ymax: 20.0}
spawn: {x: 4.0, y: 10.0, theta: 1.5708}
start_region: {x: [0.5, 19.5], y: [0.5, 19.5]}
walls:
  # The D: straight side x = 8.0 from y = 7.0 to 13.0, half circle centre (8, 10) radius 3.
  - name: d
    polygon: [
      [8.0, 7.0], [8.2615, 7.0114], [8.5209, 7.0456], [8.7765, 7.1022],
      [9.0261, 7.1809], [9.2679, 7.2811], [9.5, 7.4019], [9.7207, 7.5425],
      [9.9284, 7.7019], [10.1213, 7.8787], [10.2981, 8.0716], [10.4575, 8.2793],
      [10.5981, 8.5], [10.7189, 8.7321], [10.8191, 8.9739], [10.8978, 9.2235],
      [10.9544, 9.4791], [10.9886, 9.7385], [11.0, 10.0], [10.9886, 10.2615],
      [10.9544, 10.5209], [10.8978, 10.7765], [10.8191, 11.0261], [10.7189, 11.2679],
      [10.5981, 11.5], [10.4575, 11.7207], [10.2981, 11.9284], [10.1213, 12.1213],
      [9.9284, 12.2981], [9.7207, 12.4575], [9.5, 12.5981], [9.2679, 12.7189],
      [9.0261, 12.8191], [8.7765, 12.8978], [8.5209, 12.9544], [8.2615, 12.9886],
      [8.0, 13.0]
    ]
