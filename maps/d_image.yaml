# Rendered by: wallsim map render maps/d.yaml maps/d_image.yaml --resolution 0.05 --thickness 0.1 --image d.pgm
image: d.pgm
resolution: 0.05
origin: [-0.05, -0.05, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
# wallsim's own keys (map_server ignores them)
name: "d"
spawn: {x: 2.25, y: 7.0, theta: 1.5708}
start_region: {x: [1.25, 3.25], y: [2.0, 12.0]}
