# Rendered by: wallsim map render maps/dd_obstacles.yaml maps/dd_obstacles_image.yaml --resolution 0.05 --thickness 0.1 --image dd_obstacles.pgm
image: dd_obstacles.pgm
resolution: 0.05
origin: [-0.05, -0.05, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
# wallsim's own keys (map_server ignores them)
name: "dd_obstacles"
spawn: {x: 3.875, y: 12.0, theta: 1.5708}
start_region: {x: [3.0, 4.75], y: [7.0, 17.0]}
wall_names: ["arena", "outer_d", "inner_d", "obstacle_box_south", "obstacle_box_ne", "obstacle_box_west", "obstacle_box_inner", "obstacle_pillar_north", "obstacle_pillar_east"]
