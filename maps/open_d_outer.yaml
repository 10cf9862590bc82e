# Open floor, the outer variant: one big D (the outer D of dd: straight side 20 m, radius 10)
# with nothing inside it: up to 10 m of free floor, and the only wall that matters is the one
# that encloses the robot (the arena only boxes it in with a 1 m margin; see README.md).
name: open_d_outer
arena: {xmin: 0.0, ymin: 0.0, xmax: 13.0, ymax: 22.0}
spawn: {x: 5.0, y: 11.0, theta: 1.5708}
start_region: {x: [2.0, 7.5], y: [3.5, 18.5]}  # inside the D
walls:
  # The D: straight side x = 1.0 from y = 1.0 to 21.0, half circle centre (1, 11) radius 10.
  - name: d
    polygon: [
      [1.0, 1.0], [1.8716, 1.0381], [2.7365, 1.1519], [3.5882, 1.3407],
      [4.4202, 1.6031], [5.2262, 1.9369], [6.0, 2.3397], [6.7358, 2.8085],
      [7.4279, 3.3396], [8.0711, 3.9289], [8.6604, 4.5721], [9.1915, 5.2642],
      [9.6603, 6.0], [10.0631, 6.7738], [10.3969, 7.5798], [10.6593, 8.4118],
      [10.8481, 9.2635], [10.9619, 10.1284], [11.0, 11.0], [10.9619, 11.8716],
      [10.8481, 12.7365], [10.6593, 13.5882], [10.3969, 14.4202], [10.0631, 15.2262],
      [9.6603, 16.0], [9.1915, 16.7358], [8.6604, 17.4279], [8.0711, 18.0711],
      [7.4279, 18.6604], [6.7358, 19.1915], [6.0, 19.6603], [5.2262, 20.0631],
      [4.4202, 20.3969], [3.5882, 20.6593], [2.7365, 20.8481], [1.8716, 20.9619],
      [1.0, 21.0]
    ]
